//! `linesplat keys add|list|revoke`: API keys in the service's database (the same
//! `--data-dir` / `--database-url` as `linesplat serve`, so a key added once serves every node
//! of a PostgreSQL deployment). `add` prints the token once; only its SHA-256 is kept.
//!
//! Limits: no key rotation or expiry dates (revoke and add instead); `list` shows ids, names,
//! limits and dates, never secrets (they are not stored).

use super::auth::new_key;
use super::store::Store;
use super::ServeError;
use std::path::PathBuf;
use std::time::Duration;

/// Where the keys live (the service's database).
#[derive(Clone, Debug, clap::Args)]
pub struct DbArgs {
    /// Data directory of the service (its SQLite database lives here).
    #[arg(long, env = "LINESPLAT_DATA_DIR", default_value = "linesplat-data")]
    pub data_dir: PathBuf,
    /// Database URL (default: `sqlite://DATA_DIR/linesplat.db`), as for `linesplat serve`.
    #[arg(long, env = "LINESPLAT_DATABASE_URL")]
    pub database_url: Option<String>,
}

/// `linesplat keys ...`.
#[derive(Clone, Debug, clap::Subcommand)]
pub enum KeysCommand {
    /// Make a key and print its token (shown only this once).
    Add {
        /// A name for the key (who or what uses it).
        name: String,
        /// Submissions a minute with this key (default: the server's --rate-limit).
        #[arg(long)]
        rate_limit: Option<u32>,
        /// Most queued + running jobs of this key at once (default: no quota).
        #[arg(long)]
        max_active: Option<u32>,
        #[command(flatten)]
        db: DbArgs,
    },
    /// List the keys (ids, names, limits, dates; never secrets).
    List {
        #[command(flatten)]
        db: DbArgs,
    },
    /// Revoke a key by id: its requests are refused at once.
    Revoke {
        /// The key's id (the `ID` of `ls_ID_SECRET`, as `list` shows it).
        id: String,
        #[command(flatten)]
        db: DbArgs,
    },
}

fn url(db: &DbArgs) -> String {
    match &db.database_url {
        Some(u) => u.clone(),
        None => format!("sqlite://{}", db.data_dir.join("linesplat.db").display()),
    }
}

async fn open(db: &DbArgs) -> Result<Store, ServeError> {
    if db.database_url.is_none() {
        std::fs::create_dir_all(&db.data_dir).map_err(|e| {
            ServeError::Runtime(format!("data directory {}: {e}", db.data_dir.display()))
        })?;
    }
    Store::open(&url(db), Duration::from_secs(1))
        .await
        .map_err(ServeError::Runtime)
}

fn db_err(e: sqlx::Error) -> ServeError {
    ServeError::Runtime(format!("database: {e}"))
}

async fn run(cmd: &KeysCommand, out: &mut dyn std::io::Write) -> Result<(), ServeError> {
    let w = |out: &mut dyn std::io::Write, s: String| {
        writeln!(out, "{s}").map_err(|e| ServeError::Runtime(format!("writing output: {e}")))
    };
    match cmd {
        KeysCommand::Add {
            name,
            rate_limit,
            max_active,
            db,
        } => {
            if name.trim().is_empty() {
                return Err(ServeError::Config("keys add: the name is empty".into()));
            }
            let store = open(db).await?;
            let (row, token) = new_key(
                name.trim(),
                rate_limit.map(i64::from),
                max_active.map(i64::from),
            );
            store.add_key(&row).await.map_err(db_err)?;
            store.close().await;
            w(out, format!("id: {}", row.id))?;
            w(out, format!("token: {token}"))?;
            w(
                out,
                "(the token is shown only now; send it as Authorization: Bearer TOKEN)".into(),
            )
        }
        KeysCommand::List { db } => {
            let store = open(db).await?;
            let keys = store.keys().await.map_err(db_err)?;
            store.close().await;
            w(
                out,
                "id\tname\trate_limit\tmax_active\tcreated_ms\trevoked_ms".into(),
            )?;
            let opt = |v: Option<i64>| v.map(|n| n.to_string()).unwrap_or_else(|| "-".into());
            for k in keys {
                w(
                    out,
                    format!(
                        "{}\t{}\t{}\t{}\t{}\t{}",
                        k.id,
                        k.name,
                        opt(k.rate_limit),
                        opt(k.max_active),
                        k.created_at,
                        opt(k.revoked_at)
                    ),
                )?;
            }
            Ok(())
        }
        KeysCommand::Revoke { id, db } => {
            let store = open(db).await?;
            let done = store.revoke_key(id).await.map_err(db_err)?;
            store.close().await;
            if done {
                w(out, format!("revoked {id}"))
            } else {
                Err(ServeError::Config(format!(
                    "keys revoke {id:?}: no such key (or already revoked)"
                )))
            }
        }
    }
}

/// Runs `linesplat keys ...`, printing to stdout.
pub fn run_cli(cmd: &KeysCommand) -> Result<(), ServeError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| ServeError::Runtime(format!("starting the runtime: {e}")))?;
    rt.block_on(run(cmd, &mut std::io::stdout()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn add_list_revoke_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let db = DbArgs {
            data_dir: dir.path().to_path_buf(),
            database_url: None,
        };
        let mut out = Vec::new();
        let add = KeysCommand::Add {
            name: "ci".into(),
            rate_limit: Some(7),
            max_active: None,
            db: db.clone(),
        };
        run(&add, &mut out).await.unwrap();
        let text = String::from_utf8(out).unwrap();
        let token = text
            .lines()
            .find_map(|l| l.strip_prefix("token: "))
            .unwrap()
            .to_string();
        let id = text
            .lines()
            .find_map(|l| l.strip_prefix("id: "))
            .unwrap()
            .to_string();
        let mut out = Vec::new();
        run(&KeysCommand::List { db: db.clone() }, &mut out)
            .await
            .unwrap();
        let listed = String::from_utf8(out).unwrap();
        assert!(listed.contains(&format!("{id}\tci\t7\t-")), "{listed}");
        assert!(!listed.contains(&token[16..]), "no secret in the list");
        let store = open(&db).await.unwrap();
        let k = store
            .key_by_secret(&super::super::auth::token_hash(&token))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(k.id, id);
        let revoke = KeysCommand::Revoke {
            id: id.clone(),
            db: db.clone(),
        };
        run(&revoke, &mut Vec::new()).await.unwrap();
        assert!(store
            .key_by_secret(&k.secret_sha256)
            .await
            .unwrap()
            .is_none());
        let again = run(&revoke, &mut Vec::new()).await.unwrap_err();
        assert_eq!(again.exit_code(), 2);
        assert!(again.to_string().contains(&id));
        store.close().await;
    }
}
