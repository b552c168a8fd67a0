//! API keys in the database: add, list, revoke, look up by the SHA-256 of a secret, count the
//! unrevoked ones (authentication is on while there is one, see [`crate::service::auth`]).
//!
//! Limits: the secret itself is never stored; a revoked key stays listed.

use super::Store;
use crate::service::clock::now_ms;

/// One API key (the secret itself is never stored, only its SHA-256).
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct KeyRow {
    pub id: String,
    pub name: String,
    pub secret_sha256: String,
    /// Submissions a minute (`None`: the server's `--rate-limit`).
    pub rate_limit: Option<i64>,
    /// Queued + running jobs at once (`None`: no quota).
    pub max_active: Option<i64>,
    pub created_at: i64,
    pub revoked_at: Option<i64>,
}

const KEY_COLUMNS: &str = "id, name, secret_sha256, rate_limit, max_active, created_at, revoked_at";

impl Store {
    /// Adds an API key.
    pub async fn add_key(&self, k: &KeyRow) -> Result<(), sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query(
                "INSERT INTO api_keys (id, name, secret_sha256, rate_limit, max_active, \
                 created_at, revoked_at) VALUES ($1, $2, $3, $4, $5, $6, $7)",
            )
            .bind(&k.id)
            .bind(&k.name)
            .bind(&k.secret_sha256)
            .bind(k.rate_limit)
            .bind(k.max_active)
            .bind(k.created_at)
            .bind(k.revoked_at)
            .execute(pool)
            .await
            .map(|_| ())
        })
    }

    /// Every API key, revoked ones included, oldest first.
    pub async fn keys(&self) -> Result<Vec<KeyRow>, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_as::<_, KeyRow>(&format!(
                "SELECT {KEY_COLUMNS} FROM api_keys ORDER BY created_at, id"
            ))
            .fetch_all(pool)
            .await
        })
    }

    /// Revokes a key now; whether an unrevoked key of that id existed.
    pub async fn revoke_key(&self, id: &str) -> Result<bool, sqlx::Error> {
        let n = on_db!(self, pool, d => {
            sqlx::query("UPDATE api_keys SET revoked_at = $1 WHERE id = $2 AND revoked_at IS NULL")
                .bind(now_ms())
                .bind(id)
                .execute(pool)
                .await?
                .rows_affected()
        });
        Ok(n == 1)
    }

    /// The unrevoked key whose secret has this SHA-256 (hex).
    pub async fn key_by_secret(&self, sha256: &str) -> Result<Option<KeyRow>, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_as::<_, KeyRow>(&format!(
                "SELECT {KEY_COLUMNS} FROM api_keys WHERE secret_sha256 = $1 \
                 AND revoked_at IS NULL"
            ))
            .bind(sha256)
            .fetch_optional(pool)
            .await
        })
    }

    /// Number of unrevoked keys (authentication is on when there is one).
    pub async fn active_keys(&self) -> Result<i64, sqlx::Error> {
        on_db!(self, pool, d => {
            sqlx::query_scalar("SELECT COUNT(*) FROM api_keys WHERE revoked_at IS NULL")
                .fetch_one(pool)
                .await
        })
    }
}
