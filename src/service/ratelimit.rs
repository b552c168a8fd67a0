//! Per-client submission rate limit: a token bucket per client IP address, or per API key
//! (with the key's own rate) when authentication is on.
//!
//! Each address holds up to `per_minute` tokens, refilled continuously at `per_minute / 60`
//! a second; a submission takes one. An empty bucket answers how long until the next token,
//! which becomes the 429's `Retry-After`.
//!
//! Limits: in memory and per process (with several nodes each node has its own buckets, so a
//! key may submit up to its rate on every node); clients behind one proxy share a bucket (no
//! `X-Forwarded-For` trust); at most [`MAX_CLIENTS`] buckets are kept (full ones are dropped
//! first, as they carry no state).

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

pub const MAX_CLIENTS: usize = 10_000;

#[derive(Debug)]
pub struct RateLimiter {
    per_minute: u32,
    buckets: Mutex<HashMap<Client, (f64, Instant)>>,
}

/// Who a bucket belongs to.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Client {
    Ip(IpAddr),
    /// An API key's id.
    Key(String),
}

impl RateLimiter {
    /// `per_minute == 0` turns the limit off.
    pub fn new(per_minute: u32) -> Self {
        RateLimiter {
            per_minute,
            buckets: Mutex::new(HashMap::new()),
        }
    }

    /// Takes a token for `ip` at `now`, or says how long to wait.
    pub fn check_at(&self, ip: IpAddr, now: Instant) -> Result<(), Duration> {
        self.take(Client::Ip(ip), self.per_minute, now)
    }

    /// Takes a token for the API key `key`, whose rate is `per_minute` (0: no limit).
    pub fn check_key(&self, key: &str, per_minute: u32) -> Result<(), Duration> {
        self.take(Client::Key(key.to_string()), per_minute, Instant::now())
    }

    fn take(&self, ip: Client, per_minute: u32, now: Instant) -> Result<(), Duration> {
        if per_minute == 0 {
            return Ok(());
        }
        let cap = per_minute as f64;
        let rate = cap / 60.0;
        let mut m = self.buckets.lock().unwrap_or_else(|e| e.into_inner());
        if m.len() >= MAX_CLIENTS && !m.contains_key(&ip) {
            m.retain(|_, (t, at)| *t + now.duration_since(*at).as_secs_f64() * rate < cap);
        }
        let (tokens, at) = m.entry(ip).or_insert((cap, now));
        *tokens = (*tokens + now.duration_since(*at).as_secs_f64() * rate).min(cap);
        *at = now;
        if *tokens >= 1.0 {
            *tokens -= 1.0;
            Ok(())
        } else {
            Err(Duration::from_secs_f64((1.0 - *tokens) / rate))
        }
    }

    pub fn check(&self, ip: IpAddr) -> Result<(), Duration> {
        self.check_at(ip, Instant::now())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bucket_empties_refills_and_is_per_client() {
        let r = RateLimiter::new(3);
        let a: IpAddr = [127, 0, 0, 1].into();
        let b: IpAddr = [127, 0, 0, 2].into();
        let t0 = Instant::now();
        for _ in 0..3 {
            assert!(r.check_at(a, t0).is_ok());
        }
        let wait = r.check_at(a, t0).unwrap_err();
        assert!((wait.as_secs_f64() - 20.0).abs() < 1e-6, "{wait:?}");
        assert!(r.check_at(b, t0).is_ok());
        assert!(r.check_at(a, t0 + Duration::from_secs(21)).is_ok());
        assert!(r.check_at(a, t0 + Duration::from_secs(21)).is_err());
        assert!(RateLimiter::new(0).check_at(a, t0).is_ok());
        // Keys have their own buckets and rates.
        assert!(r.check_key("k1", 1).is_ok());
        assert!(r.check_key("k1", 1).is_err());
        assert!(r.check_key("k2", 1).is_ok());
        assert!(r.check_key("k1", 0).is_ok());
    }
}
