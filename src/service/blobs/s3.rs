//! The S3-compatible blob store (cargo feature `s3`): [`S3BlobStore`] implements
//! [`BlobStore`] over object_store's Amazon S3 client, for `serve --blob-url s3://BUCKET/PREFIX`
//! (AWS S3 or any server that speaks its API: MinIO, Ceph RGW, R2, moto, ...).
//!
//! It owns the mapping of blob keys to object names (`PREFIX/KEY`, the key checked by
//! [`check_key`] exactly as the filesystem store checks it) and of the trait's operations to S3
//! requests:
//! - `put`: one PutObject, atomic (a reader sees the old object or the new one, never part);
//! - `get`: GetObject, `ErrorKind::NotFound` when there is none;
//! - `delete_prefix`: lists the objects under `PREFIX/KEY/` and deletes them in batches
//!   (DeleteObjects); objects already gone are not an error;
//! - `list`: the names directly under `PREFIX/KEY/` (the first segment of every object name
//!   below it, names with a leading dot left out, as on the filesystem), each with the newest
//!   LastModified of its objects: a job "directory" is as old as its last write, as a
//!   directory's modification time is its last change;
//! - `check`: writes `PREFIX/.ready` and reads it back within [`CHECK_TIMEOUT`] (no blob key
//!   starts with a dot, so it cannot collide with one).
//!
//! Endpoint, region and credentials come from the standard AWS environment through
//! `AmazonS3Builder::from_env` (`AWS_ENDPOINT_URL`, `AWS_REGION`, `AWS_ACCESS_KEY_ID`,
//! `AWS_SECRET_ACCESS_KEY`, `AWS_SESSION_TOKEN`, `AWS_ALLOW_HTTP=true` for a plain-http
//! endpoint, ...), then [`S3Location::options`] over it. With an endpoint set, requests are
//! path-style (`ENDPOINT/BUCKET/KEY`).
//!
//! Limits: whole blobs in memory and one PUT each (S3 takes up to 5 GiB; uploads are bounded by
//! the upload limit far below that). `delete_prefix` is not atomic: a failure part way leaves
//! some objects, which the sweeper removes later as orphans once their job row is gone. `list`
//! reads every object under the prefix (one LIST request per 1000 objects) each sweep.
//! Transient failures (5xx, connection errors) are retried by object_store for up to
//! [`RETRY_TIMEOUT`].

use super::{check_key, BlobStore, S3Location};
use futures_util::future::BoxFuture;
use futures_util::{StreamExt, TryStreamExt};
use object_store::aws::{AmazonS3, AmazonS3Builder, AmazonS3ConfigKey};
use object_store::path::Path;
use object_store::{ObjectStore, ObjectStoreExt, PutPayload, RetryConfig};
use std::collections::BTreeMap;
use std::io;
use std::time::{Duration, SystemTime};

/// Longest readiness check (a probe write and read).
pub const CHECK_TIMEOUT: Duration = Duration::from_secs(10);

/// How long object_store retries a failing request.
pub const RETRY_TIMEOUT: Duration = Duration::from_secs(30);

/// The probe object of [`BlobStore::check`], under the prefix.
const PROBE: &str = ".ready";

/// Blobs as objects in an S3-compatible bucket.
pub struct S3BlobStore {
    store: AmazonS3,
    prefix: String,
    /// `s3://BUCKET/PREFIX`, for errors.
    url: String,
}

impl std::fmt::Debug for S3BlobStore {
    // Not the client's: its settings hold the credentials.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "S3BlobStore({})", self.url)
    }
}

fn invalid(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

impl S3BlobStore {
    /// A client for `location` (settings from the AWS environment, then its options). Sends
    /// nothing: a wrong endpoint or bucket shows at the first call ([`BlobStore::check`]).
    pub fn open(location: &S3Location) -> io::Result<S3BlobStore> {
        let url = location.to_string();
        if check_key(&location.bucket).is_err() || location.bucket.contains('/') {
            return Err(invalid(format!("{url}: bad bucket name")));
        }
        if !location.prefix.is_empty() {
            check_key(&location.prefix).map_err(|_| invalid(format!("{url}: bad prefix")))?;
        }
        let mut b = AmazonS3Builder::from_env()
            .with_bucket_name(&location.bucket)
            .with_retry(RetryConfig {
                retry_timeout: RETRY_TIMEOUT,
                ..RetryConfig::default()
            });
        for (k, v) in &location.options {
            let key: AmazonS3ConfigKey = k
                .parse()
                .map_err(|e| invalid(format!("{url}: setting {k:?}: {e}")))?;
            b = b.with_config(key, v);
        }
        let store = b.build().map_err(|e| invalid(format!("{url}: {e}")))?;
        Ok(S3BlobStore {
            store,
            prefix: location.prefix.clone(),
            url,
        })
    }

    /// The object name of `name` under the prefix (`name` already checked).
    fn object(&self, name: &str) -> Path {
        if self.prefix.is_empty() {
            Path::from(name)
        } else {
            Path::from(format!("{}/{name}", self.prefix))
        }
    }

    /// Checks a key and names its object.
    fn path(&self, key: &str) -> io::Result<Path> {
        check_key(key)?;
        Ok(self.object(key))
    }

    fn error(&self, key: &str, e: object_store::Error) -> io::Error {
        match e {
            object_store::Error::NotFound { .. } => io::Error::new(
                io::ErrorKind::NotFound,
                format!("blob {key:?} not found in {}", self.url),
            ),
            e => io::Error::other(format!("blob {key:?} in {}: {e}", self.url)),
        }
    }

    async fn probe(&self) -> io::Result<()> {
        let path = self.object(PROBE);
        self.store
            .put(&path, PutPayload::from_static(b"ok"))
            .await
            .map_err(|e| self.error(PROBE, e))?;
        let back = self
            .store
            .get(&path)
            .await
            .map_err(|e| self.error(PROBE, e))?
            .bytes()
            .await
            .map_err(|e| self.error(PROBE, e))?;
        if back.as_ref() != b"ok" {
            return Err(io::Error::other(format!(
                "{}: the probe object {PROBE} read back {} bytes other than those written",
                self.url,
                back.len()
            )));
        }
        Ok(())
    }
}

/// The names directly under `dir` of `objects` (the first segment of each name below it, names
/// with a leading dot left out), each with the newest time of the objects below it, by name.
fn newest_by_name(
    dir: &Path,
    objects: impl IntoIterator<Item = (Path, SystemTime)>,
) -> Vec<(String, SystemTime)> {
    let mut newest: BTreeMap<String, SystemTime> = BTreeMap::new();
    for (name, t) in objects {
        let Some(first) = name.prefix_match(dir).and_then(|mut rest| rest.next()) else {
            continue;
        };
        let first = first.as_ref();
        if first.starts_with('.') {
            continue;
        }
        newest
            .entry(first.to_string())
            .and_modify(|m| *m = (*m).max(t))
            .or_insert(t);
    }
    newest.into_iter().collect()
}

impl BlobStore for S3BlobStore {
    fn put<'a>(&'a self, key: &'a str, bytes: Vec<u8>) -> BoxFuture<'a, io::Result<()>> {
        Box::pin(async move {
            let path = self.path(key)?;
            self.store
                .put(&path, PutPayload::from(bytes))
                .await
                .map_err(|e| self.error(key, e))?;
            Ok(())
        })
    }

    fn get<'a>(&'a self, key: &'a str) -> BoxFuture<'a, io::Result<Vec<u8>>> {
        Box::pin(async move {
            let path = self.path(key)?;
            let got = self
                .store
                .get(&path)
                .await
                .map_err(|e| self.error(key, e))?;
            let bytes = got.bytes().await.map_err(|e| self.error(key, e))?;
            Ok(Vec::from(bytes))
        })
    }

    fn delete_prefix<'a>(&'a self, prefix: &'a str) -> BoxFuture<'a, io::Result<()>> {
        Box::pin(async move {
            let dir = self.path(prefix)?;
            // A listing is by whole segments: `jobs/a` lists `jobs/a/...`, not `jobs/ab/...`.
            let names = self.store.list(Some(&dir)).map_ok(|m| m.location).boxed();
            let mut deleted = self.store.delete_stream(names);
            while let Some(r) = deleted.next().await {
                match r {
                    Ok(_) | Err(object_store::Error::NotFound { .. }) => {}
                    Err(e) => return Err(self.error(prefix, e)),
                }
            }
            Ok(())
        })
    }

    fn list<'a>(&'a self, prefix: &'a str) -> BoxFuture<'a, io::Result<Vec<(String, SystemTime)>>> {
        Box::pin(async move {
            let dir = self.path(prefix)?;
            let objects: Vec<(Path, SystemTime)> = self
                .store
                .list(Some(&dir))
                .map_ok(|m| (m.location, SystemTime::from(m.last_modified)))
                .try_collect()
                .await
                .map_err(|e| self.error(prefix, e))?;
            Ok(newest_by_name(&dir, objects))
        })
    }

    fn check(&self) -> BoxFuture<'_, io::Result<()>> {
        Box::pin(async move {
            match tokio::time::timeout(CHECK_TIMEOUT, self.probe()).await {
                Ok(r) => r,
                Err(_) => Err(io::Error::new(
                    io::ErrorKind::TimedOut,
                    format!("{}: no answer within {CHECK_TIMEOUT:?}", self.url),
                )),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn location(bucket: &str, prefix: &str) -> S3Location {
        S3Location {
            bucket: bucket.into(),
            prefix: prefix.into(),
            options: vec![
                ("aws_endpoint".into(), "http://127.0.0.1:9".into()),
                ("aws_allow_http".into(), "true".into()),
                ("aws_region".into(), "us-east-1".into()),
                ("aws_access_key_id".into(), "k".into()),
                ("aws_secret_access_key".into(), "s".into()),
            ],
        }
    }

    #[test]
    fn object_names_are_the_checked_key_under_the_prefix() {
        let s = S3BlobStore::open(&location("b", "lin/esplat")).unwrap();
        assert_eq!(
            s.path("jobs/j1/input").unwrap().as_ref(),
            "lin/esplat/jobs/j1/input"
        );
        assert_eq!(s.object(PROBE).as_ref(), "lin/esplat/.ready");
        let s = S3BlobStore::open(&location("b", "")).unwrap();
        assert_eq!(s.path("jobs/j1/input").unwrap().as_ref(), "jobs/j1/input");
        for k in [
            "", "../x", "a/../b", "a//b", "/a", ".ready", "a/b c", "a\\b",
        ] {
            assert_eq!(
                s.path(k).unwrap_err().kind(),
                io::ErrorKind::InvalidInput,
                "{k:?}"
            );
        }
    }

    #[test]
    fn a_listing_names_the_first_segments_with_their_newest_time() {
        let t = |s: u64| SystemTime::UNIX_EPOCH + Duration::from_secs(s);
        let objects = [
            ("p/jobs/j1/input", 10),
            ("p/jobs/j1/result.svg", 30),
            ("p/jobs/j1/deeper/x", 20),
            ("p/jobs/j10/input", 5),
            ("p/jobs/loose", 7),
            ("p/jobs/.ready", 1),
            ("p/jobsx/input", 99),
            ("p/jobs", 98),
            ("q/jobs/j3/input", 97),
        ]
        .map(|(n, s)| (Path::from(n), t(s)));
        assert_eq!(
            newest_by_name(&Path::from("p/jobs"), objects),
            vec![
                ("j1".to_string(), t(30)),
                ("j10".to_string(), t(5)),
                ("loose".to_string(), t(7)),
            ]
        );
    }

    #[tokio::test]
    async fn a_dead_endpoint_fails_the_check_in_time() {
        // A port nothing listens on.
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let mut l = location("b", "p");
        l.options[0].1 = format!("http://127.0.0.1:{port}");
        let s = S3BlobStore::open(&l).unwrap();
        let t = std::time::Instant::now();
        let e = s.check().await.unwrap_err();
        assert!(t.elapsed() < CHECK_TIMEOUT + Duration::from_secs(5), "{e}");
        assert!(e.to_string().contains("s3://b/p"), "{e}");
    }

    #[test]
    fn bad_locations_and_settings_are_named() {
        let e = S3BlobStore::open(&location("a/b", "")).unwrap_err();
        assert!(e.to_string().contains("bad bucket name"), "{e}");
        let e = S3BlobStore::open(&location("b", "x/../y")).unwrap_err();
        assert!(e.to_string().contains("bad prefix"), "{e}");
        let mut l = location("b", "");
        l.options.push(("aws_no_such_setting".into(), "1".into()));
        let e = S3BlobStore::open(&l).unwrap_err();
        assert!(e.to_string().contains("\"aws_no_such_setting\""), "{e}");
        // Credentials never show in the Debug form.
        assert!(!format!("{l:?}").contains("\"s\""), "{l:?}");
    }
}
