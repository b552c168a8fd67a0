//! The S3-compatible blob store (feature `s3`) against a real local S3 server: moto
//! (`pip install "moto[server]==5.2.7"`), one `moto_server` per test on a free 127.0.0.1 port.
//! The store's operations and key checks; a job through `linesplat serve --blob-url s3://...`
//! (settings from the AWS_* environment) with its blobs in the bucket; /readyz following the
//! bucket.
//!
//! moto_server is `LINESPLAT_TEST_S3` if set (then it must start), else one on PATH, else the
//! CI venv's (`.onnx-venv/bin/moto_server`). Without one each test prints that it is skipped and
//! passes, except under `CI=true`, where it fails.
use crate::support::service::*;
use linesplat::service::blobs::{BlobLocation, BlobStore, S3Location};
use linesplat::service::blobs_s3::S3BlobStore;
use serde_json::{json, Value};
use std::io;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime};

const BUCKET: &str = "linesplat-test";

/// A child process killed when dropped, so a failing test leaves nothing running.
struct Kill(Child);

impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A moto S3 server with the bucket [`BUCKET`].
struct Moto {
    _proc: Kill,
    endpoint: String,
    _log: tempfile::NamedTempFile,
}

fn on_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

fn executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    p.metadata()
        .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

/// The moto_server to run and whether it was asked for by name (`LINESPLAT_TEST_S3`).
fn moto_command() -> Option<(PathBuf, bool)> {
    if let Some(p) = std::env::var_os("LINESPLAT_TEST_S3").filter(|p| !p.is_empty()) {
        return Some((PathBuf::from(p), true));
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .map(|d| d.join("moto_server"))
        .chain([PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".onnx-venv/bin/moto_server")])
        .find(|p| executable(p))
        .map(|p| (p, false))
}

/// Skips the test (a line saying why), or fails it on CI.
fn skip(test: &str, why: &str) -> Option<Moto> {
    assert!(
        !on_ci(),
        "{test}: {why}; CI must run the S3 tests (.ci/run installs moto[server])"
    );
    say(&format!(
        "SKIPPED {test}: {why} (pip install \"moto[server]==5.2.7\" or set \
         LINESPLAT_TEST_S3=/path/to/moto_server)"
    ));
    None
}

impl Moto {
    /// Starts moto on a free port and makes the bucket; `None` (said) when there is no moto.
    async fn start(test: &str) -> Option<Moto> {
        let Some((cmd, named)) = moto_command() else {
            return skip(test, "no moto_server found");
        };
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port();
        let log = tempfile::NamedTempFile::new().expect("log file");
        let err = log.reopen().expect("log file");
        let child = Command::new(&cmd)
            .args(["-H", "127.0.0.1", "-p", &port.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::from(err))
            .spawn();
        let mut proc = match child {
            Ok(c) => Kill(c),
            Err(e) if !named => return skip(test, &format!("{} does not run: {e}", cmd.display())),
            Err(e) => panic!("LINESPLAT_TEST_S3={}: {e}", cmd.display()),
        };
        let endpoint = format!("http://127.0.0.1:{port}");
        let t = Instant::now();
        let c = client();
        loop {
            if let Ok(Some(status)) = proc.0.try_wait() {
                let text = std::fs::read_to_string(log.path()).unwrap_or_default();
                let why = format!("{} exited ({status}): {}", cmd.display(), text.trim());
                if named {
                    panic!("LINESPLAT_TEST_S3: {why}");
                }
                return skip(test, &why);
            }
            // moto needs no signature: an unsigned CreateBucket will do.
            if let Ok(r) = c.put(format!("{endpoint}/{BUCKET}")).send().await {
                assert!(r.status().is_success(), "creating the bucket: {r:?}");
                break;
            }
            assert!(
                t.elapsed() < Duration::from_secs(60),
                "moto did not answer on {endpoint} within 60 s"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        Some(Moto {
            _proc: proc,
            endpoint,
            _log: log,
        })
    }

    /// `s3://bucket/prefix` on this server, its settings given (not from the environment).
    fn location(&self, bucket: &str, prefix: &str) -> S3Location {
        S3Location {
            bucket: bucket.into(),
            prefix: prefix.into(),
            options: self
                .env()
                .into_iter()
                .map(|(k, v)| (k.to_ascii_lowercase(), v))
                .collect(),
        }
    }

    /// The AWS environment of a client of this server.
    fn env(&self) -> Vec<(&'static str, String)> {
        vec![
            ("AWS_ENDPOINT_URL", self.endpoint.clone()),
            ("AWS_ALLOW_HTTP", "true".into()),
            ("AWS_REGION", "us-east-1".into()),
            ("AWS_ACCESS_KEY_ID", "testing".into()),
            ("AWS_SECRET_ACCESS_KEY", "testing".into()),
        ]
    }

    fn store(&self, prefix: &str) -> S3BlobStore {
        S3BlobStore::open(&self.location(BUCKET, prefix)).expect("S3 store")
    }
}

async fn names(s: &dyn BlobStore, prefix: &str) -> Vec<String> {
    let mut n: Vec<String> = s
        .list(prefix)
        .await
        .unwrap()
        .into_iter()
        .map(|e| e.0)
        .collect();
    n.sort();
    n
}

#[tokio::test]
async fn puts_gets_lists_and_deletes_objects_in_a_real_bucket() {
    let Some(m) = Moto::start("puts_gets_lists_and_deletes_objects_in_a_real_bucket").await else {
        return;
    };
    let before = SystemTime::now() - Duration::from_secs(60);
    let s = m.store("t/one");
    s.check().await.unwrap();
    s.put("jobs/j1/input", b"first".to_vec()).await.unwrap();
    s.put("jobs/j1/input", b"second".to_vec()).await.unwrap();
    s.put("jobs/j1/result.svg", b"<svg/>".to_vec())
        .await
        .unwrap();
    s.put("jobs/j10/input", b"ten".to_vec()).await.unwrap();
    s.put("jobs/j2/input", vec![]).await.unwrap();
    s.put("other/x", b"x".to_vec()).await.unwrap();
    assert_eq!(s.get("jobs/j1/input").await.unwrap(), b"second");
    assert_eq!(s.get("jobs/j2/input").await.unwrap(), b"");
    for missing in ["jobs/j1/nothing", "jobs/j1", "jobs/j3/input"] {
        let e = s.get(missing).await.unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::NotFound, "{missing}: {e}");
    }

    // Names directly under the prefix, as the sweeper lists job directories.
    let listed = s.list("jobs").await.unwrap();
    let after = SystemTime::now() + Duration::from_secs(60);
    for (name, t) in &listed {
        assert!(before < *t && *t < after, "{name}: {t:?}");
    }
    assert_eq!(names(&s, "jobs").await, ["j1", "j10", "j2"]);
    assert_eq!(names(&s, "jobs/j1").await, ["input", "result.svg"]);
    assert!(names(&s, "nothing").await.is_empty());
    // The probe object of `check` is under the prefix but never listed.
    assert_eq!(names(&m.store("t"), "one").await, ["jobs", "other"]);
    // Another prefix of the same bucket is another store.
    let s2 = m.store("t/two");
    assert!(names(&s2, "jobs").await.is_empty());
    assert_eq!(
        s2.get("jobs/j1/input").await.unwrap_err().kind(),
        io::ErrorKind::NotFound
    );

    // By whole segments: jobs/j1 is not a prefix of jobs/j10.
    s.delete_prefix("jobs/j1").await.unwrap();
    s.delete_prefix("jobs/j1").await.unwrap();
    s.delete_prefix("jobs/never").await.unwrap();
    for gone in ["jobs/j1/input", "jobs/j1/result.svg"] {
        assert_eq!(
            s.get(gone).await.unwrap_err().kind(),
            io::ErrorKind::NotFound
        );
    }
    assert_eq!(s.get("jobs/j10/input").await.unwrap(), b"ten");
    assert_eq!(names(&s, "jobs").await, ["j10", "j2"]);

    for bad in [
        "", "../x", "a/../b", "a//b", "/a", ".ready", "a/b c", "a\\b",
    ] {
        let kinds = [
            s.put(bad, b"x".to_vec()).await.unwrap_err().kind(),
            s.get(bad).await.unwrap_err().kind(),
            s.delete_prefix(bad).await.unwrap_err().kind(),
            s.list(bad).await.unwrap_err().kind(),
        ];
        assert_eq!(kinds, [io::ErrorKind::InvalidInput; 4], "{bad:?}");
    }
    assert_eq!(names(&m.store("t"), "one").await, ["jobs", "other"]);

    // A bucket that does not exist fails the check and the writes, with its name.
    let none = S3BlobStore::open(&m.location("no-such-bucket", "")).unwrap();
    let e = none.check().await.unwrap_err();
    assert!(e.to_string().contains("s3://no-such-bucket"), "{e}");
    assert!(none.put("jobs/a/input", b"x".to_vec()).await.is_err());
}

/// `linesplat serve` as a child process (killed when dropped) and its base URL.
fn serve(args: &[&str], env: &[(&str, String)], dir: &Path) -> (ServeProcess, String) {
    let all = ["--workers", "1"].iter().chain(args).copied();
    let p = spawn_serve(all, env, &dir.join("serve.log"));
    let base = p.base.clone();
    (p, base)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_through_serve_blob_url_s3_keeps_its_files_in_the_bucket() {
    let Some(m) =
        Moto::start("a_job_through_serve_blob_url_s3_keeps_its_files_in_the_bucket").await
    else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let url = format!("s3://{BUCKET}/e2e/run");
    let (_node, base) = serve(
        &["--blob-url", &url, "--data-dir", data.to_str().unwrap()],
        &m.env(),
        tmp.path(),
    );
    let spec = spec();
    let c = client();
    let (st, _, r) = call(spec, c.get(format!("{base}/readyz")), "GET", "/readyz").await;
    assert_eq!(st, 200, "{r:?}");

    let opts = json!({"iterations": 10, "seed": 3});
    let (st, _, job) = call(
        spec,
        c.post(format!("{base}/v1/jobs"))
            .header("prefer", "wait=60")
            .multipart(form(Some(png(64, 2, 7)), Some(&opts))),
        "POST",
        "/v1/jobs",
    )
    .await;
    let job = job.unwrap_or(Value::Null);
    assert_eq!(
        (st, job["status"].as_str()),
        (200, Some("succeeded")),
        "{job}"
    );
    let id = job["id"].as_str().unwrap();
    let r = c
        .get(format!("{base}/v1/jobs/{id}/result?format=svg"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let svg = r.bytes().await.unwrap();
    assert!(
        String::from_utf8_lossy(&svg).contains("<path"),
        "{}",
        String::from_utf8_lossy(&svg)
    );

    // The files are objects under the prefix, not files in the data directory.
    let bucket = m.store("e2e/run");
    assert_eq!(
        bucket.get(&format!("jobs/{id}/result.svg")).await.unwrap(),
        svg
    );
    assert!(!bucket
        .get(&format!("jobs/{id}/input"))
        .await
        .unwrap()
        .is_empty());
    assert_eq!(names(&bucket, "jobs").await, [id]);
    assert!(data.join("linesplat.db").exists());
    assert!(!data.join("blobs").exists(), "no blob directory");

    // Deleting the job removes its objects.
    let (st, _, _) = call(
        spec,
        c.delete(format!("{base}/v1/jobs/{id}")),
        "DELETE",
        "/v1/jobs/{id}",
    )
    .await;
    assert_eq!(st, 204);
    assert!(names(&bucket, "jobs").await.is_empty());
}

#[tokio::test]
async fn readiness_follows_the_bucket() {
    let Some(m) = Moto::start("readiness_follows_the_bucket").await else {
        return;
    };
    let loc = m.location(BUCKET, "ready");
    let s = TestServer::start(|c| c.blobs = BlobLocation::S3(loc)).await;
    let spec = spec();
    let c = client();
    let (st, _, _) = call(spec, c.get(s.url("/readyz")), "GET", "/readyz").await;
    assert_eq!(st, 200);
    assert!(!s.dir.path().join("blobs").exists(), "no blob directory");
    drop(m);
    let (st, h, p) = call(spec, c.get(s.url("/readyz")), "GET", "/readyz").await;
    assert_eq!(st, 503, "{p:?}");
    assert!(h.contains_key("retry-after"));
    s.stop().await;
}
