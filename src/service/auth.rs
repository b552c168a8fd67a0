//! API keys: who a request comes from, and which jobs it may see.
//!
//! A key is a token `ls_ID_SECRET` made by `linesplat keys add` and shown once; the database
//! keeps only its SHA-256 (the token holds 256 random bits, so a fast hash is enough: there is
//! nothing to brute-force, unlike a password). Clients send `Authorization: Bearer TOKEN`.
//!
//! Authentication is off while no unrevoked key exists (a local single-user run: every
//! request is [`Caller::Open`]) and on as soon as one does: then every `/v1/` request needs a
//! valid key (401 otherwise), every job belongs to the key that submitted it, and a key sees
//! only its own jobs: another key's job answers 404, exactly like a job that does not exist.
//! Health, readiness, metrics and the OpenAPI document stay open.
//!
//! Limits: whether keys exist is cached for [`MODE_TTL`], so a key added on another node (or by
//! the CLI) turns authentication on within that time; a revoked key is refused at once (every
//! request looks its key up). Jobs submitted while authentication was off have no owner and
//! are not visible to any key.

use super::problem::{Code, Problem};
use super::store::{JobRow, KeyRow};
use super::Shared;
use axum::extract::FromRequestParts;
use axum::http::request::Parts;
use axum::http::{header, HeaderMap};
use sha2::{Digest, Sha256};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long "authentication is on / off" is cached.
pub const MODE_TTL: Duration = Duration::from_secs(1);

/// Who sent a request.
#[derive(Clone, Debug)]
pub enum Caller {
    /// Authentication is off.
    Open,
    /// A valid key.
    Key(KeyRow),
}

impl Caller {
    /// The owner recorded on the jobs this caller submits, and the filter of its listings.
    pub fn owner(&self) -> Option<&str> {
        match self {
            Caller::Open => None,
            Caller::Key(k) => Some(&k.id),
        }
    }

    /// Whether the caller may see `job`.
    pub fn may_see(&self, job: &JobRow) -> bool {
        match self {
            Caller::Open => true,
            Caller::Key(k) => job.owner.as_deref() == Some(k.id.as_str()),
        }
    }
}

/// The cached authentication mode.
#[derive(Debug, Default)]
pub struct AuthMode {
    on: Mutex<Option<(Instant, bool)>>,
}

impl AuthMode {
    async fn on(&self, s: &Shared) -> Result<bool, Problem> {
        let cached = *self.on.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((at, on)) = cached {
            if at.elapsed() < MODE_TTL {
                return Ok(on);
            }
        }
        let on = s.store.active_keys().await? > 0;
        *self.on.lock().unwrap_or_else(|e| e.into_inner()) = Some((Instant::now(), on));
        Ok(on)
    }
}

/// Hex SHA-256 of a token, as stored.
pub fn token_hash(token: &str) -> String {
    let d = Sha256::digest(token.as_bytes());
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// A new key (to store) and its token (to show once).
pub fn new_key(name: &str, rate_limit: Option<i64>, max_active: Option<i64>) -> (KeyRow, String) {
    let id = uuid::Uuid::new_v4().simple().to_string()[..12].to_string();
    let secret = format!(
        "{}{}",
        uuid::Uuid::new_v4().simple(),
        uuid::Uuid::new_v4().simple()
    );
    let token = format!("ls_{id}_{secret}");
    let row = KeyRow {
        id,
        name: name.to_string(),
        secret_sha256: token_hash(&token),
        rate_limit,
        max_active,
        created_at: super::clock::now_ms(),
        revoked_at: None,
    };
    (row, token)
}

fn unauthorized(detail: &str) -> Problem {
    Problem::new(Code::Unauthorized, detail)
}

/// Resolves the caller of a request.
pub async fn caller(s: &Shared, headers: &HeaderMap) -> Result<Caller, Problem> {
    if !s.auth.on(s).await? {
        return Ok(Caller::Open);
    }
    let Some(v) = headers.get(header::AUTHORIZATION) else {
        return Err(unauthorized(
            "this service needs an API key: send Authorization: Bearer TOKEN",
        ));
    };
    let text = v.to_str().unwrap_or("").trim();
    let token = match text.split_once(' ') {
        Some((scheme, t)) if scheme.eq_ignore_ascii_case("bearer") => t.trim(),
        _ => return Err(unauthorized("expected Authorization: Bearer TOKEN")),
    };
    match s.store.key_by_secret(&token_hash(token)).await? {
        Some(k) => Ok(Caller::Key(k)),
        None => Err(unauthorized("unknown or revoked API key")),
    }
}

impl FromRequestParts<Arc<Shared>> for Caller {
    type Rejection = Problem;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &Arc<Shared>,
    ) -> Result<Self, Self::Rejection> {
        caller(state, &parts.headers).await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_random_and_only_their_hash_is_kept() {
        let (a, ta) = new_key("a", Some(5), None);
        let (b, tb) = new_key("b", None, Some(2));
        assert_ne!(ta, tb);
        assert!(ta.starts_with(&format!("ls_{}_", a.id)));
        assert_eq!(a.secret_sha256, token_hash(&ta));
        assert_ne!(a.secret_sha256, b.secret_sha256);
        assert!(!a.secret_sha256.contains(&ta[16..]));
        assert_eq!(a.secret_sha256.len(), 64);
        assert_eq!((a.rate_limit, b.max_active), (Some(5), Some(2)));
    }
}
