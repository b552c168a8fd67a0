//! A full disk: a blob store over a real directory whose writes fail with ENOSPC ("No space
//! left on device") once it is told the disk is full, first for results only (the disk fills
//! during a fit), then for every write. Nothing accepted is lost, nothing partial is visible,
//! and the server keeps serving and recovers once there is room again.

use super::{get_job, result, submit};
use crate::support::service::*;
use futures_util::future::BoxFuture;
use linesplat::service::blobs::{BlobStore, FsBlobStore};
use serde_json::json;
use std::io;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;
use std::time::SystemTime;

const ROOM: u8 = 0;
const FULL_FOR_RESULTS: u8 = 1;
const FULL: u8 = 2;

struct FillingDisk {
    inner: FsBlobStore,
    state: AtomicU8,
}

fn no_space() -> io::Error {
    io::Error::from_raw_os_error(28)
}

impl FillingDisk {
    fn refuses(&self, key: &str) -> bool {
        match self.state.load(Ordering::SeqCst) {
            FULL => true,
            FULL_FOR_RESULTS => key.contains("/result"),
            _ => false,
        }
    }
}

impl BlobStore for FillingDisk {
    fn put<'a>(&'a self, key: &'a str, bytes: Vec<u8>) -> BoxFuture<'a, io::Result<()>> {
        if self.refuses(key) {
            return Box::pin(async { Err(no_space()) });
        }
        self.inner.put(key, bytes)
    }
    fn get<'a>(&'a self, key: &'a str) -> BoxFuture<'a, io::Result<Vec<u8>>> {
        self.inner.get(key)
    }
    fn delete_prefix<'a>(&'a self, prefix: &'a str) -> BoxFuture<'a, io::Result<()>> {
        self.inner.delete_prefix(prefix)
    }
    fn list<'a>(&'a self, prefix: &'a str) -> BoxFuture<'a, io::Result<Vec<(String, SystemTime)>>> {
        self.inner.list(prefix)
    }
    fn check(&self) -> BoxFuture<'_, io::Result<()>> {
        if self.state.load(Ordering::SeqCst) == FULL {
            return Box::pin(async { Err(no_space()) });
        }
        self.inner.check()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_fails_the_job_or_refuses_the_upload_and_loses_nothing() {
    let spec = Spec::load();
    let root = tempfile::tempdir().unwrap();
    let disk = Arc::new(FillingDisk {
        inner: FsBlobStore::open(root.path()).unwrap(),
        state: AtomicU8::new(ROOM),
    });
    let s = TestServer::start_with_blobs(disk.clone(), |_| {}).await;
    let wait = [("prefer", "wait=30")];
    let opts = json!({"iterations": 4});
    let (st, _, before) = submit(&spec, &s, form(Some(png(48, 1, 1)), Some(&opts)), &wait).await;
    assert_eq!((st, before["status"].as_str()), (200, Some("succeeded")));
    let before_id = before["id"].as_str().unwrap().to_string();
    let before_svg = result(&s, &before_id, "?format=svg", None)
        .await
        .bytes()
        .await
        .unwrap();

    // The disk fills during the fit: the job fails at once, saying why.
    disk.state.store(FULL_FOR_RESULTS, Ordering::SeqCst);
    let (st, _, failed) = submit(&spec, &s, form(Some(png(48, 1, 2)), Some(&opts)), &wait).await;
    assert_eq!(st, 200, "{failed}");
    assert_eq!(failed["status"], "failed", "{failed}");
    assert_eq!(failed["error"]["code"], "storage_failed", "{failed}");
    let detail = failed["error"]["detail"].as_str().unwrap();
    assert!(detail.contains("No space left on device"), "{detail}");
    let failed_id = failed["id"].as_str().unwrap();
    // No result of it is visible, in any format.
    for format in ["svg", "json"] {
        let r = result(&s, failed_id, &format!("?format={format}"), None).await;
        assert_eq!(r.status(), 409, "{format}");
        let p: serde_json::Value = r.json().await.unwrap();
        assert_eq!(p["code"], "job_not_succeeded");
    }

    // Full for every write: the upload is refused with 507 and nothing is queued.
    disk.state.store(FULL, Ordering::SeqCst);
    let listed = |v: &serde_json::Value| v["jobs"].as_array().unwrap().len();
    let (_, _, list) = call(&spec, client().get(s.url("/v1/jobs")), "GET", "/v1/jobs").await;
    let jobs_before = listed(&list.unwrap());
    let (st, h, p) = submit(&spec, &s, form(Some(png(48, 1, 3)), Some(&opts)), &[]).await;
    assert_eq!(st, 507, "{p}");
    assert_eq!(p["code"], "insufficient_storage");
    assert!(h.contains_key("retry-after"));
    let (_, _, list) = call(&spec, client().get(s.url("/v1/jobs")), "GET", "/v1/jobs").await;
    assert_eq!(listed(&list.unwrap()), jobs_before, "nothing was queued");
    // Readiness says so; reads still work.
    let r = client().get(s.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), 503);
    let again = result(&s, &before_id, "?format=svg", None)
        .await
        .bytes()
        .await
        .unwrap();
    assert_eq!(again, before_svg, "what was stored before is untouched");

    // Room again: ready, and new jobs succeed.
    disk.state.store(ROOM, Ordering::SeqCst);
    let r = client().get(s.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let (_, _, after) = submit(&spec, &s, form(Some(png(48, 1, 4)), Some(&opts)), &wait).await;
    assert_eq!(after["status"], "succeeded", "{after}");
    let (_, j) = get_job(&spec, &s, failed_id).await;
    assert_eq!(j["status"], "failed", "the failed job stays failed: {j}");
    s.stop().await;
}
