//! Blob storage for uploads and results: the small [`BlobStore`] trait every store
//! implements, the key rules they share ([`check_key`]), and `--blob-url` ([`BlobLocation`],
//! [`open`]), which picks the store: the local filesystem ([`fs`], the embedded default, or a
//! shared directory of several nodes) or, with the cargo feature `s3`, an S3-compatible
//! object store (`s3`).
//!
//! Keys are relative paths of `/`-separated segments (`jobs/<id>/result.svg`); each segment is
//! checked by [`check_key`] (no `..`, no leading dot, ASCII letters, digits, `-`, `_`, `.`
//! only), so a key cannot escape a store and means the same in every store. Writes are atomic
//! in every store: a reader (or a crash) never sees half a blob.
//!
//! Dependencies: the stores depend on this module; this module names them only to construct
//! one in [`open`].
//!
//! Limits: whole blobs in memory (uploads are bounded by the upload limit); no listing beyond
//! the top-level job directories the sweeper needs.

pub mod fs;
#[cfg(feature = "s3")]
pub mod s3;

pub use fs::FsBlobStore;
#[cfg(feature = "s3")]
pub use s3::S3BlobStore;

use futures_util::future::BoxFuture;
use std::io;
use std::path::PathBuf;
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
        BlobLocation::S3(s) => Ok(Arc::new(s3::S3BlobStore::open(s)?)),
        #[cfg(not(feature = "s3"))]
        BlobLocation::S3(_) => Err(io::Error::new(
            io::ErrorKind::Unsupported,
            "this build has no S3 support (cargo feature `s3`): rebuild with --features s3",
        )),
    }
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
