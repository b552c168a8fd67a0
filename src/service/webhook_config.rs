//! The webhook settings of the server, as the configuration holds them: which hosts a job
//! may name ([`AllowList`]), the signing secret ([`Secret`], `whsec_<base64>`), and the
//! tries, backoff and timeout of a delivery ([`WebhookConfig`]).
//!
//! Owns the parsing of the allow-list entries (`host`, `host:port`, `[v6]`, `[v6]:port`,
//! `*.domain`, `*.domain:port`) and of the secret, and how a URL's host matches the list
//! ([`AllowList::matches`]: an exact entry wins over a wildcard, which matches names below its
//! domain and never an IP address).
//!
//! Dependencies: none in the service; [`super::config`] builds a [`WebhookConfig`] from the
//! flags, and [`super::webhooks`] (the delivery) reads it.
//!
//! Limits: one secret (no rotation with several signatures); the wait between tries doubles
//! up to [`MAX_BACKOFF`].

use base64::Engine;
use std::net::{IpAddr, Ipv6Addr};
use std::time::Duration;

/// Longest wait between two tries.
pub const MAX_BACKOFF: Duration = Duration::from_secs(3600);

/// The signing secret, decoded. Its `Debug` does not show it.
#[derive(Clone, PartialEq, Eq)]
pub struct Secret(Vec<u8>);

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Secret({} bytes)", self.0.len())
    }
}

impl Secret {
    /// Parses `whsec_<base64>` (Standard Webhooks; 24 to 64 bytes once decoded).
    pub fn parse(text: &str) -> Result<Secret, String> {
        let t = text.trim();
        let Some(b64) = t.strip_prefix("whsec_") else {
            return Err("expected a secret of the form whsec_<base64>".into());
        };
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(b64)
            .map_err(|e| format!("the part after whsec_ is not base64: {e}"))?;
        if !(24..=64).contains(&bytes.len()) {
            return Err(format!(
                "the secret decodes to {} bytes; expected 24 to 64",
                bytes.len()
            ));
        }
        Ok(Secret(bytes))
    }

    pub fn bytes(&self) -> &[u8] {
        &self.0
    }
}

/// One allow-list entry.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Allowed {
    /// Lower case; IPv6 without brackets; for a wildcard, the domain after `*.`.
    host: String,
    port: Option<u16>,
    wildcard: bool,
}

/// Hosts (and ports) webhooks may go to. Empty: webhooks are off.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AllowList(Vec<Allowed>);

/// How a host matched the allow-list.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Match {
    /// Named exactly: its addresses may be internal ones.
    Exact,
    /// Through a `*.domain` entry: public addresses only.
    Wildcard,
}

/// A host as a URL gives it, without the brackets of an IPv6 address.
pub(super) fn bare_host(h: &str) -> &str {
    h.strip_prefix('[')
        .and_then(|x| x.strip_suffix(']'))
        .unwrap_or(h)
}

impl AllowList {
    /// Parses entries `host`, `host:port`, `[v6]`, `[v6]:port`, `*.domain` or `*.domain:port`;
    /// blank entries are skipped.
    pub fn parse(entries: &[String]) -> Result<AllowList, String> {
        let mut out = Vec::new();
        for raw in entries {
            let e = raw.trim().to_ascii_lowercase();
            if e.is_empty() {
                continue;
            }
            let bad = |why: &str| format!("allow-list entry {raw:?}: {why}");
            if e.contains('/') || e.contains('@') || e.contains("://") {
                return Err(bad("expected host or host:port, not a URL"));
            }
            // A bare IPv6 address (no brackets, several colons) has no port.
            let (host, port) = if e.parse::<Ipv6Addr>().is_ok() {
                (e.clone(), None)
            } else if let Some(rest) = e.strip_prefix('[') {
                let (h, tail) = rest
                    .split_once(']')
                    .ok_or_else(|| bad("unclosed [ of an IPv6 address"))?;
                let port = match tail {
                    "" => None,
                    t => Some(
                        t.strip_prefix(':')
                            .and_then(|p| p.parse::<u16>().ok())
                            .ok_or_else(|| bad("expected :PORT after ]"))?,
                    ),
                };
                (h.to_string(), port)
            } else {
                match e.rsplit_once(':') {
                    Some((h, p)) => (
                        h.to_string(),
                        Some(
                            p.parse::<u16>()
                                .map_err(|_| bad("the port is not a number"))?,
                        ),
                    ),
                    None => (e.clone(), None),
                }
            };
            let (host, wildcard) = match host.strip_prefix("*.") {
                Some(h) => (h.to_string(), true),
                None => (host, false),
            };
            let host = host.trim_end_matches('.').to_string();
            if host.is_empty()
                || host.contains('*')
                || (host.contains(':') && host.parse::<Ipv6Addr>().is_err())
                || !host
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_' | ':'))
            {
                return Err(bad("not a host name or IP address"));
            }
            out.push(Allowed {
                host,
                port,
                wildcard,
            });
        }
        Ok(AllowList(out))
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// How `host` (as a URL gives it: lower case, IPv6 in brackets) with `port` matches; an
    /// exact entry wins over a wildcard.
    pub fn matches(&self, host: &str, port: u16) -> Option<Match> {
        let host = bare_host(host).trim_end_matches('.');
        let mut found = None;
        for a in &self.0 {
            if a.port.is_some_and(|p| p != port) {
                continue;
            }
            if !a.wildcard && a.host == host {
                return Some(Match::Exact);
            }
            // `*.domain`: a name below the domain (never an IP address).
            if a.wildcard
                && host.parse::<IpAddr>().is_err()
                && host
                    .strip_suffix(a.host.as_str())
                    .is_some_and(|p| p.len() > 1 && p.ends_with('.'))
            {
                found = Some(Match::Wildcard);
            }
        }
        found
    }
}

/// The webhook settings of the server.
#[derive(Clone, Debug)]
pub struct WebhookConfig {
    pub allow: AllowList,
    /// Needed when `allow` is not empty (the configuration checks it).
    pub secret: Option<Secret>,
    /// Tries per delivery, the first included.
    pub attempts: u32,
    /// Wait before the second try; each later wait doubles, up to [`MAX_BACKOFF`].
    pub backoff: Duration,
    /// Longest try (resolving, connecting, sending, the answer's status).
    pub timeout: Duration,
}

impl Default for WebhookConfig {
    fn default() -> Self {
        WebhookConfig {
            allow: AllowList::default(),
            secret: None,
            attempts: 6,
            backoff: Duration::from_secs(10),
            timeout: Duration::from_secs(10),
        }
    }
}

impl WebhookConfig {
    /// Whether jobs may name webhooks here.
    pub fn enabled(&self) -> bool {
        !self.allow.is_empty() && self.secret.is_some()
    }

    /// Wait after the failed try number `attempt` (1-based).
    pub fn backoff_after(&self, attempt: i64) -> Duration {
        let exp = attempt.clamp(1, 32) as u32 - 1;
        self.backoff
            .checked_mul(1u32 << exp.min(31))
            .unwrap_or(MAX_BACKOFF)
            .min(MAX_BACKOFF)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn list(e: &[&str]) -> AllowList {
        AllowList::parse(&e.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn secrets_are_standard_webhooks_base64() {
        let s = Secret::parse("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw").unwrap();
        assert_eq!(s.bytes().len(), 24);
        assert!(!format!("{s:?}").contains("MfKQ"));
        assert!(Secret::parse("MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw").is_err());
        assert!(Secret::parse("whsec_!!").is_err());
        assert!(Secret::parse("whsec_c2hvcnQ=")
            .unwrap_err()
            .contains("5 bytes"));
    }

    #[test]
    fn allow_list_entries_and_matching() {
        let a = list(&[
            "Hooks.Example.com",
            "127.0.0.1:9000",
            "*.corp.example",
            "[::1]",
        ]);
        assert_eq!(a.matches("hooks.example.com", 80), Some(Match::Exact));
        assert_eq!(a.matches("hooks.example.com", 8080), Some(Match::Exact));
        assert_eq!(a.matches("127.0.0.1", 9000), Some(Match::Exact));
        assert_eq!(a.matches("127.0.0.1", 9001), None);
        assert_eq!(a.matches("a.b.corp.example", 80), Some(Match::Wildcard));
        assert_eq!(a.matches("corp.example", 80), None);
        assert_eq!(a.matches("evilcorp.example", 80), None);
        assert_eq!(list(&["*.0.0.1"]).matches("127.0.0.1", 80), None);
        assert_eq!(a.matches("[::1]", 80), Some(Match::Exact));
        assert_eq!(a.matches("example.com", 80), None);
        for bad in ["http://x", "a:b", "*", "*.x:99999", "[::1", "a b", "x/y"] {
            assert!(AllowList::parse(&[bad.to_string()]).is_err(), "{bad}");
        }
        assert!(list(&["", " "]).is_empty());
    }

    #[test]
    fn backoff_doubles_and_is_capped() {
        let c = WebhookConfig {
            backoff: Duration::from_secs(2),
            ..WebhookConfig::default()
        };
        assert_eq!(c.backoff_after(1), Duration::from_secs(2));
        assert_eq!(c.backoff_after(3), Duration::from_secs(8));
        assert_eq!(c.backoff_after(40), MAX_BACKOFF);
        assert_eq!(c.backoff_after(-5), Duration::from_secs(2));
    }
}
