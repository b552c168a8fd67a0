//! Blob storage for uploads and results behind the small [`BlobStore`] trait, with the local
//! filesystem implementation [`FsBlobStore`] (the embedded default, or a shared directory of
//! several nodes) and, with the cargo feature `s3`, an S3-compatible object store
//! (`super::blobs_s3`). [`open`] picks one from `--blob-url`.
//!
//! Keys are relative paths of `/`-separated segments (`jobs/<id>/result.svg`); each segment is
//! checked by [`check_key`] (no `..`, no leading dot, ASCII letters, digits, `-`, `_`, `.`
//! only), so a key cannot escape the store. A write goes to a temporary file in the same
//! directory, is flushed to disk, then renamed over the final name, so a reader (or a crash)
//! never sees half a blob.
//!
//! Limits: whole blobs in memory (uploads are bounded by the upload limit); no listing beyond
//! the top-level job directories the sweeper needs.

use futures_util::future::BoxFuture;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::SystemTime;

/// Whether this build has the S3-compatible store (cargo feature `s3`).
pub const S3: bool = cfg!(feature = "s3");

/// Where blobs live.
pub trait BlobStore: Send + Sync + 'static {
    /// Writes `bytes` under `key`, atomically (readers see the old blob or the new one).
    fn put<'a>(&'a self, key: &'a str, bytes: Vec<u8>) -> BoxFuture<'a, io::Result<()>>;
    /// Reads the blob, `ErrorKind::NotFound` when there is none.
    fn get<'a>(&'a self, key: &'a str) -> BoxFuture<'a, io::Result<Vec<u8>>>;
    /// Removes every blob whose key starts with `prefix/` (a missing prefix is not an error).
    fn delete_prefix<'a>(&'a self, prefix: &'a str) -> BoxFuture<'a, io::Result<()>>;
    /// The names directly under `prefix/` with their last modification time.
    fn list<'a>(&'a self, prefix: &'a str) -> BoxFuture<'a, io::Result<Vec<(String, SystemTime)>>>;
    /// Checks that the store can be written (readiness probe).
    fn check(&self) -> BoxFuture<'_, io::Result<()>>;
}

/// Where the blobs live: `--blob-url`, checked.
#[derive(Clone, Debug, PartialEq)]
pub enum BlobLocation {
    /// A directory: `DATA_DIR/blobs` (the default), `file:///PATH` or a plain path (a shared
    /// directory of several nodes).
    Dir(PathBuf),
    /// An S3-compatible bucket: `s3://BUCKET[/PREFIX]`.
    S3(S3Location),
}

/// A bucket, a key prefix in it, and object-store settings.
#[derive(Clone, PartialEq)]
pub struct S3Location {
    pub bucket: String,
    /// Prepended to every key (`PREFIX/jobs/...`); empty for none.
    pub prefix: String,
    /// Settings over the `AWS_*` environment, as object_store's `AmazonS3ConfigKey` names them
    /// (`aws_endpoint`, `aws_allow_http`, `aws_access_key_id`, ...); no flag sets them, they are
    /// for embedders and tests.
    pub options: Vec<(String, String)>,
}

impl std::fmt::Debug for S3Location {
    // The option values may hold credentials: only their names are shown.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("S3Location")
            .field("bucket", &self.bucket)
            .field("prefix", &self.prefix)
            .field(
                "options",
                &self.options.iter().map(|o| &o.0).collect::<Vec<_>>(),
            )
            .finish()
    }
}

impl std::fmt::Display for S3Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "s3://{}", self.bucket)?;
        if !self.prefix.is_empty() {
            write!(f, "/{}", self.prefix)?;
        }
        Ok(())
    }
}

impl std::fmt::Display for BlobLocation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BlobLocation::Dir(d) => write!(f, "{}", d.display()),
            BlobLocation::S3(s) => s.fmt(f),
        }
    }
}

impl BlobLocation {
    /// Parses `--blob-url`: `s3://BUCKET[/PREFIX]` (the bucket one key segment, the prefix a
    /// key, see [`check_key`]), `file:///ABSOLUTE/PATH`, or a directory path. `s3://` in a
    /// build without the feature `s3` is an error that says so.
    pub fn parse(url: &str) -> Result<BlobLocation, String> {
        let Some((scheme, rest)) = url.split_once("://") else {
            if url.is_empty() {
                return Err("an empty location".into());
            }
            return Ok(BlobLocation::Dir(PathBuf::from(url)));
        };
        match scheme.to_ascii_lowercase().as_str() {
            "s3" => {
                if !S3 {
                    return Err(
                        "this build has no S3 support (cargo feature `s3`): rebuild with \
                         --features s3"
                            .into(),
                    );
                }
                let rest = rest.trim_end_matches('/');
                let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
                if bucket.is_empty() {
                    return Err("no bucket: expected s3://BUCKET[/PREFIX]".into());
                }
                if check_key(bucket).is_err() {
                    return Err(format!(
                        "bad bucket name {bucket:?}: expected ASCII letters, digits, `-`, `_`, `.`"
                    ));
                }
                if !prefix.is_empty() && check_key(prefix).is_err() {
                    return Err(format!(
                        "bad prefix {prefix:?}: expected `/`-separated segments of ASCII \
                         letters, digits, `-`, `_`, `.` (none empty or starting with a dot)"
                    ));
                }
                Ok(BlobLocation::S3(S3Location {
                    bucket: bucket.to_string(),
                    prefix: prefix.to_string(),
                    options: Vec::new(),
                }))
            }
            "file" => match rest.strip_prefix('/') {
                Some(_) => Ok(BlobLocation::Dir(PathBuf::from(rest))),
                None => Err("expected file:///ABSOLUTE/PATH (no host)".into()),
            },
            other => Err(format!(
                "unsupported scheme {other:?}: expected s3://BUCKET[/PREFIX], file:///PATH or a \
                 directory path"
            )),
        }
    }
}

/// Opens the store at `location`: the directory is created if missing; an S3 client is made
/// (nothing is sent until the first call).
pub fn open(location: &BlobLocation) -> io::Result<Arc<dyn BlobStore>> {
    match location {
        BlobLocation::Dir(d) => Ok(Arc::new(FsBlobStore::open(d)?)),
        #[cfg(feature = "s3")]
        BlobLocation::S3(s) => Ok(Arc::new(super::blobs_s3::S3BlobStore::open(s)?)),
        #[cfg(not(feature = "s3"))]
        BlobLocation::S3(_) => Err(io::Error::new(
            io::ErrorKind::Unsupported,
            "this build has no S3 support (cargo feature `s3`): rebuild with --features s3",
        )),
    }
}

/// Blobs as files under a root directory.
#[derive(Clone, Debug)]
pub struct FsBlobStore {
    root: PathBuf,
}

fn bad_key(key: &str) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, format!("bad blob key {key:?}"))
}

/// Checks a key: non-empty `/`-separated segments, each non-empty, not starting with a dot,
/// of ASCII letters, digits, `-`, `_` and `.` only. Every store checks its keys with this, so
/// a key means the same (and is refused the same) whichever store holds it.
pub fn check_key(key: &str) -> io::Result<()> {
    let seg_ok = |seg: &str| {
        !seg.is_empty()
            && !seg.starts_with('.')
            && seg
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.')
    };
    if key.is_empty() || !key.split('/').all(seg_ok) {
        return Err(bad_key(key));
    }
    Ok(())
}

/// Checks a key and maps it under `root`.
fn key_path(root: &Path, key: &str) -> io::Result<PathBuf> {
    check_key(key)?;
    let mut p = root.to_path_buf();
    p.extend(key.split('/'));
    Ok(p)
}

fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    use std::io::Write;
    let dir = path.parent().ok_or_else(|| bad_key("(no parent)"))?;
    std::fs::create_dir_all(dir)?;
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| bad_key("(no name)"))?;
    let tmp = dir.join(format!(".{name}.{}.tmp", uuid::Uuid::new_v4().simple()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        // The rename is durable once the directory is synced.
        std::fs::File::open(dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

impl FsBlobStore {
    /// A store rooted at `root` (created if missing).
    pub fn open(root: impl Into<PathBuf>) -> io::Result<Self> {
        let root = root.into();
        std::fs::create_dir_all(&root)?;
        Ok(FsBlobStore { root })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    async fn blocking<T: Send + 'static>(
        f: impl FnOnce() -> io::Result<T> + Send + 'static,
    ) -> io::Result<T> {
        tokio::task::spawn_blocking(f)
            .await
            .map_err(|e| io::Error::other(format!("blob task failed: {e}")))?
    }
}

impl BlobStore for FsBlobStore {
    fn put<'a>(&'a self, key: &'a str, bytes: Vec<u8>) -> BoxFuture<'a, io::Result<()>> {
        Box::pin(async move {
            let path = key_path(&self.root, key)?;
            Self::blocking(move || write_atomic(&path, &bytes)).await
        })
    }

    fn get<'a>(&'a self, key: &'a str) -> BoxFuture<'a, io::Result<Vec<u8>>> {
        Box::pin(async move {
            let path = key_path(&self.root, key)?;
            tokio::fs::read(path).await
        })
    }

    fn delete_prefix<'a>(&'a self, prefix: &'a str) -> BoxFuture<'a, io::Result<()>> {
        Box::pin(async move {
            let path = key_path(&self.root, prefix)?;
            match tokio::fs::remove_dir_all(&path).await {
                Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
                r => r,
            }
        })
    }

    fn list<'a>(&'a self, prefix: &'a str) -> BoxFuture<'a, io::Result<Vec<(String, SystemTime)>>> {
        Box::pin(async move {
            let path = key_path(&self.root, prefix)?;
            Self::blocking(move || {
                let mut out = Vec::new();
                let rd = match std::fs::read_dir(&path) {
                    Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(out),
                    r => r?,
                };
                for e in rd {
                    let e = e?;
                    let Ok(name) = e.file_name().into_string() else {
                        continue;
                    };
                    if name.starts_with('.') {
                        continue;
                    }
                    let modified = e.metadata()?.modified()?;
                    out.push((name, modified));
                }
                Ok(out)
            })
            .await
        })
    }

    fn check(&self) -> BoxFuture<'_, io::Result<()>> {
        Box::pin(async move {
            let path = self.root.join(".ready");
            Self::blocking(move || write_atomic(&path, b"ok")).await
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_root(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "linesplat-blobs-{name}-{}",
            uuid::Uuid::new_v4().simple()
        ));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn keys_cannot_escape_the_root() {
        let r = Path::new("/r");
        assert_eq!(
            key_path(r, "jobs/a/b.svg").unwrap(),
            Path::new("/r/jobs/a/b.svg")
        );
        for k in [
            "", "../x", "a/../b", "a//b", "/a", ".hidden", "a/b c", "a\\b",
        ] {
            assert!(key_path(r, k).is_err(), "{k:?}");
        }
    }

    #[tokio::test]
    async fn put_get_list_delete() {
        let root = temp_root("roundtrip");
        let s = FsBlobStore::open(&root).unwrap();
        s.put("jobs/j1/input", b"first".to_vec()).await.unwrap();
        s.put("jobs/j1/input", b"second".to_vec()).await.unwrap();
        s.put("jobs/j2/input", b"x".to_vec()).await.unwrap();
        assert_eq!(s.get("jobs/j1/input").await.unwrap(), b"second");
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(root.join("jobs/j1"))
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names, vec!["input".to_string()]);
        let mut jobs: Vec<_> = s
            .list("jobs")
            .await
            .unwrap()
            .into_iter()
            .map(|e| e.0)
            .collect();
        jobs.sort();
        assert_eq!(jobs, vec!["j1".to_string(), "j2".to_string()]);
        s.delete_prefix("jobs/j1").await.unwrap();
        s.delete_prefix("jobs/j1").await.unwrap();
        assert_eq!(
            s.get("jobs/j1/input").await.unwrap_err().kind(),
            io::ErrorKind::NotFound
        );
        s.check().await.unwrap();
        std::fs::remove_dir_all(root).unwrap();
    }
}
