//! kill -9 at exact steps (besides crash.rs's mid-fit kill): the real binary, started with
//! `LINESPLAT_CRASH_AT` (see `linesplat::service::crashpoint`), kills itself with SIGKILL
//! while storing an upload, right after committing one, after claiming a job, between writing
//! results and recording them, and in the middle of the retention sweep. It is then started
//! again over the same data directory, and the client does what a client of this API does
//! after a lost answer: it submits again with the same `Idempotency-Key`. Every job the client
//! submitted must then succeed exactly once: one job per key, one `succeeded` and one `done`
//! event each, results that parse.

use crate::support::service::*;
use linesplat::engine::export::read_drawing;
use serde_json::{json, Value};
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(120);

/// One submission: its key, file (an image, or an animated GIF for a clip) and options.
struct Sub {
    key: String,
    png: Vec<u8>,
    opts: Value,
}

/// A clip job: an animated GIF of three drawings.
fn clip_sub(key: &str) -> Sub {
    Sub {
        key: key.into(),
        png: animated_gif(&[png(96, 3, 1), png(96, 3, 2), png(96, 3, 3)]),
        opts: json!({"iterations": 10}),
    }
}

fn subs(point: &str, n: usize, opts: Value) -> Vec<Sub> {
    (0..n)
        .map(|i| Sub {
            key: format!("{point}-{i}"),
            png: png(128, 4, i as u64 + 1),
            opts: opts.clone(),
        })
        .collect()
}

fn start(dir: &Path, db: &str, log: &str, crash: Option<&str>, extra: &[&str]) -> ServeProcess {
    let data = dir.join("data");
    let mut args: Vec<std::ffi::OsString> = [
        "--workers",
        "1",
        "--lease-seconds",
        "1",
        "--database-url",
        db,
        "--shutdown-grace-seconds",
        "0",
    ]
    .iter()
    .map(|s| s.into())
    .collect();
    args.push("--data-dir".into());
    args.push(data.into_os_string());
    args.extend(extra.iter().map(|s| s.into()));
    let env: Vec<(&str, String)> = crash
        .map(|c| vec![("LINESPLAT_CRASH_AT", c.to_string())])
        .unwrap_or_default();
    spawn_serve(args, &env, &dir.join(log))
}

/// Submits; `None` when the answer never came (the server died).
async fn submit(c: &reqwest::Client, base: &str, s: &Sub) -> Option<(u16, Value)> {
    let r = c
        .post(format!("{base}/v1/jobs"))
        .header("idempotency-key", &s.key)
        .multipart(form(Some(s.png.clone()), Some(&s.opts)))
        .send()
        .await
        .ok()?;
    let st = r.status().as_u16();
    let v: Value = r.json().await.ok()?;
    spec().check("POST", "/v1/jobs", st, "application/json", Some(&v));
    Some((st, v))
}

/// Submits each in turn until an answer is lost; returns how many were answered 202.
async fn submit_until_lost(c: &reqwest::Client, base: &str, subs: &[Sub]) -> usize {
    let mut accepted = 0;
    for s in subs {
        match submit(c, base, s).await {
            Some((202, _)) => accepted += 1,
            Some((st, v)) => panic!("{}: {st} {v}", s.key),
            None => break,
        }
    }
    accepted
}

/// Waits until the process killed itself at `point`.
fn died_at(p: &mut ServeProcess, point: &str) {
    let t = Instant::now();
    let status = loop {
        if let Some(st) = p.child.try_wait().unwrap() {
            break st;
        }
        assert!(
            t.elapsed() < T,
            "never reached the crash point {point}; log:\n{}",
            std::fs::read_to_string(&p.log).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(status.signal(), Some(9), "killed by SIGKILL: {status}");
    let log = std::fs::read_to_string(&p.log).unwrap();
    assert!(
        log.contains(&format!("crash point {point} reached")),
        "died elsewhere; log:\n{log}"
    );
}

async fn get(c: &reqwest::Client, base: &str, path: &str) -> (u16, Value) {
    let r = c.get(format!("{base}{path}")).send().await.expect("get");
    let st = r.status().as_u16();
    (st, r.json().await.unwrap_or(Value::Null))
}

/// After the restart: submits every one again with its key (a replay for those that were
/// committed), waits for all, and checks that each succeeded exactly once. Returns the jobs.
async fn all_succeed_once(c: &reqwest::Client, base: &str, subs: &[Sub]) -> Vec<Value> {
    let mut ids = Vec::new();
    for s in subs {
        let (st, v) = submit(c, base, s)
            .await
            .expect("answered after the restart");
        assert!(matches!(st, 200 | 202), "{}: {st} {v}", s.key);
        ids.push(v["id"].as_str().unwrap().to_string());
    }
    let mut unique = ids.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), subs.len(), "one job per key: {ids:?}");
    let mut finals = Vec::new();
    for id in &ids {
        let t = Instant::now();
        let v = loop {
            let (st, v) = get(c, base, &format!("/v1/jobs/{id}")).await;
            assert_eq!(st, 200, "{v}");
            spec().check("GET", "/v1/jobs/{id}", 200, "application/json", Some(&v));
            if terminal(&v) {
                break v;
            }
            assert!(t.elapsed() < T, "job {id} did not finish: {v}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        assert_eq!(v["status"], "succeeded", "{v}");
        let clip = v["kind"] == "clip";
        let query = if clip {
            "format=json&frame=1"
        } else {
            "format=json"
        };
        let r = c
            .get(format!("{base}/v1/jobs/{id}/result?{query}"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        read_drawing(&r.bytes().await.unwrap()).expect("the result parses");
        let r = c
            .get(format!("{base}/v1/jobs/{id}/events"))
            .send()
            .await
            .unwrap();
        let evs = read_sse(r, T, |e| e.event == "done").await.0;
        let done = evs.iter().filter(|e| e.event == "done").count();
        let succeeded = evs
            .iter()
            .filter(|e| e.event == "status" && e.data.contains("\"succeeded\""))
            .count();
        assert_eq!((done, succeeded), (1, 1), "job {id} ended once: {evs:?}");
        finals.push(v);
    }
    finals
}

async fn job_count(c: &reqwest::Client, base: &str) -> usize {
    let (st, v) = get(c, base, "/v1/jobs?limit=100").await;
    assert_eq!(st, 200, "{v}");
    v["jobs"].as_array().unwrap().len()
}

/// Job directories in the blob store.
fn blob_dirs(dir: &Path) -> usize {
    std::fs::read_dir(dir.join("data/blobs/jobs"))
        .map(|d| d.count())
        .unwrap_or(0)
}

async fn setup() -> (tempfile::TempDir, String) {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(tmp.path().join("data")).unwrap();
    let url = db_url(&tmp.path().join("data")).await;
    (tmp, url)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_while_an_upload_is_stored_loses_no_accepted_job() {
    let (tmp, url) = setup().await;
    let c = client();
    let jobs = subs("upload", 3, json!({"iterations": 10}));
    let mut p = start(tmp.path(), &url, "1.log", Some("upload-stored:3"), &[]);
    assert_eq!(submit_until_lost(&c, &p.base, &jobs).await, 2);
    died_at(&mut p, "upload-stored");
    let p = start(tmp.path(), &url, "2.log", None, &[]);
    all_succeed_once(&c, &p.base, &jobs).await;
    assert_eq!(job_count(&c, &p.base).await, 3);
    // The upload that died before its row left a directory no job names (the sweeper removes
    // such directories once they are older than its grace period).
    assert_eq!(blob_dirs(tmp.path()), 4);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_after_a_commit_before_the_202_keeps_the_job_and_the_key_finds_it() {
    let (tmp, url) = setup().await;
    let c = client();
    let jobs = subs("commit", 2, json!({"iterations": 10}));
    let mut p = start(tmp.path(), &url, "1.log", Some("upload-committed:2"), &[]);
    assert_eq!(submit_until_lost(&c, &p.base, &jobs).await, 1);
    died_at(&mut p, "upload-committed");
    let p = start(tmp.path(), &url, "2.log", None, &[]);
    let r = c
        .post(format!("{}/v1/jobs", p.base))
        .header("idempotency-key", &jobs[1].key)
        .multipart(form(Some(jobs[1].png.clone()), Some(&jobs[1].opts)))
        .send()
        .await
        .unwrap();
    assert_eq!(
        r.headers().get("idempotent-replayed").map(|v| v.as_bytes()),
        Some(&b"true"[..]),
        "the job committed before the crash is found by its key"
    );
    all_succeed_once(&c, &p.base, &jobs).await;
    assert_eq!(job_count(&c, &p.base).await, 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_right_after_a_claim_runs_the_job_again_once() {
    let (tmp, url) = setup().await;
    let c = client();
    let jobs = subs("claim", 3, json!({"iterations": 10}));
    let mut p = start(tmp.path(), &url, "1.log", Some("claimed"), &[]);
    let answered = submit_until_lost(&c, &p.base, &jobs).await;
    died_at(&mut p, "claimed");
    assert!(answered <= 3);
    let p = start(tmp.path(), &url, "2.log", None, &[]);
    let finals = all_succeed_once(&c, &p.base, &jobs).await;
    // The first job was claimed, lost with the process, and claimed again after its lease.
    assert_eq!(finals[0]["attempts"], 2, "{}", finals[0]);
    assert_eq!(job_count(&c, &p.base).await, 3);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_between_writing_results_and_recording_them_runs_the_job_again_once() {
    let (tmp, url) = setup().await;
    let c = client();
    let jobs = subs(
        "result",
        3,
        json!({"iterations": 10, "outputs": ["svg", "json"]}),
    );
    let mut p = start(tmp.path(), &url, "1.log", Some("result-written"), &[]);
    submit_until_lost(&c, &p.base, &jobs).await;
    died_at(&mut p, "result-written");
    let p = start(tmp.path(), &url, "2.log", None, &[]);
    let finals = all_succeed_once(&c, &p.base, &jobs).await;
    assert_eq!(finals[0]["attempts"], 2, "{}", finals[0]);
    assert_eq!(job_count(&c, &p.base).await, 3);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_in_the_retention_sweep_loses_no_other_job() {
    let (tmp, url) = setup().await;
    let c = client();
    let first = subs("sweep", 1, json!({"iterations": 0}));
    // Still queued or fitting when the sweep comes (a finished one would expire too).
    let rest: Vec<Sub> = (0..2)
        .map(|i| Sub {
            key: format!("sweep-rest-{i}"),
            png: png(512, 40, 90 + i),
            opts: json!({"iterations": 2000, "time_limit": 2}),
        })
        .collect();
    // Finished jobs expire after 1 s; the sweeper looks every 0.2 s.
    let short = ["--retention-seconds", "1", "--sweep-seconds", "0.2"];
    let mut p = start(tmp.path(), &url, "1.log", Some("sweep-deleted"), &short);
    let (st, v) = submit(&c, &p.base, &first[0]).await.expect("answered");
    assert_eq!(st, 202, "{v}");
    let id = v["id"].as_str().unwrap().to_string();
    let t = Instant::now();
    loop {
        let (_, v) = get(&c, &p.base, &format!("/v1/jobs/{id}")).await;
        if v["status"] == "succeeded" {
            break;
        }
        assert!(t.elapsed() < T, "{v}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Jobs accepted while the first one's expiry comes near.
    submit_until_lost(&c, &p.base, &rest).await;
    died_at(&mut p, "sweep-deleted");
    let p = start(tmp.path(), &url, "2.log", None, &[]);
    all_succeed_once(&c, &p.base, &rest).await;
    // The swept job is gone (its row went before the crash); only its files are left, for
    // the sweeper's orphan pass.
    let (st, _) = get(&c, &p.base, &format!("/v1/jobs/{id}")).await;
    assert_eq!(st, 404);
    assert_eq!(job_count(&c, &p.base).await, 2);
    assert!(tmp.path().join("data/blobs/jobs").join(&id).exists());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_mid_clip_runs_the_clip_again_once() {
    let (tmp, url) = setup().await;
    let c = client();
    // The clip's first result file is written, then the process dies before recording it.
    let jobs = vec![clip_sub("clip-0"), clip_sub("clip-1")];
    let mut p = start(tmp.path(), &url, "1.log", Some("result-written"), &[]);
    submit_until_lost(&c, &p.base, &jobs).await;
    died_at(&mut p, "result-written");
    let p = start(tmp.path(), &url, "2.log", None, &[]);
    let finals = all_succeed_once(&c, &p.base, &jobs).await;
    assert_eq!(finals[0]["kind"], "clip", "{}", finals[0]);
    assert_eq!(finals[0]["attempts"], 2, "{}", finals[0]);
    assert_eq!(finals[0]["input"]["frames"], 3, "{}", finals[0]);
    assert_eq!(job_count(&c, &p.base).await, 2);
}
