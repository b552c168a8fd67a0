//! The filesystem blob store, [`FsBlobStore`]: blobs as files under a root directory (the
//! embedded default `DATA_DIR/blobs`, or a directory several nodes share).
//!
//! Algorithm: a key maps to the path of its segments under the root, after [`check_key`]. A
//! write goes to a temporary file (`.NAME.<uuid>.tmp`) in the same directory, is flushed to
//! disk, then renamed over the final name, and the directory is synced, so a reader (or a
//! crash) sees the old blob or the new one. File operations run on the blocking pool.
//!
//! Limits: `list` reads one directory level; names with a leading dot (temporary files, the
//! readiness probe) are never listed. A shared directory must offer an atomic rename.

use super::{bad_key, check_key, BlobStore};
use futures_util::future::BoxFuture;
use std::io;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

/// Blobs as files under a root directory.
#[derive(Clone, Debug)]
pub struct FsBlobStore {
    root: PathBuf,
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
