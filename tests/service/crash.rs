//! Crash safety of the service with the real binary: start `linesplat serve`, submit jobs,
//! kill -9 it in the middle of a fit, start it again over the same data directory, and check
//! that every accepted job finishes exactly once and that none is lost.

use crate::support::service::*;
use linesplat::engine::export::read_drawing;
use linesplat::service::store::Store;
use serde_json::{json, Value};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// Starts the binary on any free port; returns the process and its base URL.
fn start(dir: &Path, db: &str, log: &str) -> (ServeProcess, String) {
    let data = dir.join("data");
    let p = spawn_serve(
        [
            "--workers".as_ref(),
            "1".as_ref(),
            "--lease-seconds".as_ref(),
            "1".as_ref(),
            "--data-dir".as_ref(),
            data.as_os_str(),
            "--database-url".as_ref(),
            db.as_ref(),
            "--shutdown-grace-seconds".as_ref(),
            "0".as_ref(),
            "--progress-interval".as_ref(),
            "0.02".as_ref(),
        ] as [&std::ffi::OsStr; 12],
        &[],
        &dir.join(log),
    );
    let base = p.base.clone();
    (p, base)
}

async fn job(c: &reqwest::Client, base: &str, id: &str) -> Value {
    let v = c
        .get(format!("{base}/v1/jobs/{id}"))
        .send()
        .await
        .expect("get")
        .json()
        .await
        .expect("json");
    spec().check("GET", "/v1/jobs/{id}", 200, "application/json", Some(&v));
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_mid_fit_then_restart_every_accepted_job_finishes_exactly_once() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(tmp.path().join("data")).unwrap();
    let url = db_url(&tmp.path().join("data")).await;
    let (mut child, base) = start(tmp.path(), &url, "first.log");
    let c = client();
    let mut ids = Vec::new();
    let jobs = [
        (
            png(512, 40, 99),
            json!({"iterations": 2000, "seed": 3, "time_limit": 3}),
        ),
        (png(128, 4, 1), json!({"iterations": 20})),
        (png(128, 4, 2), json!({"iterations": 20})),
        (png(96, 3, 3), json!({"iterations": 0})),
    ];
    for (img, opts) in jobs {
        let r = c
            .post(format!("{base}/v1/jobs"))
            .multipart(form(Some(img), Some(&opts)))
            .send()
            .await
            .expect("submit");
        assert_eq!(r.status(), 202, "accepted");
        let v: Value = r.json().await.unwrap();
        ids.push(v["id"].as_str().unwrap().to_string());
    }
    // Kill -9 while the first job is fitting.
    let t = Instant::now();
    loop {
        let v = job(&c, &base, &ids[0]).await;
        // Fitting: the coarse or the geometry stage (a loaded machine may spend the whole
        // time limit in the coarse stage).
        let stage = v["progress"]["stage"].as_str().unwrap_or("");
        if v["status"] == "running" && matches!(stage, "coarse" | "geometry") {
            break;
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "never saw the fit running: {v}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    child.child.kill().expect("kill -9");
    child.child.wait().expect("reaped");

    // Nothing accepted is lost: every job is in the database, the killed one still running.
    {
        let store = Store::open(&url, Duration::from_secs(3600)).await.unwrap();
        for id in &ids {
            assert!(
                store.exists(id).await.unwrap(),
                "job {id} survived the crash"
            );
        }
        assert_eq!(store.job(&ids[0]).await.unwrap().unwrap().status, "running");
        store.close().await;
    }

    let (mut child, base) = start(tmp.path(), &url, "second.log");
    let t = Instant::now();
    let mut finals = Vec::new();
    for id in &ids {
        loop {
            let v = job(&c, &base, id).await;
            if terminal(&v) {
                finals.push(v);
                break;
            }
            assert!(
                t.elapsed() < Duration::from_secs(120),
                "job {id} did not finish: {v}"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
    for v in &finals {
        assert_eq!(v["status"], "succeeded", "{v}");
        let r = c
            .get(format!(
                "{base}/v1/jobs/{}/result?format=json",
                v["id"].as_str().unwrap()
            ))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let d = read_drawing(&r.bytes().await.unwrap()).expect("result parses");
        assert_eq!(d.width as u64, v["input"]["width"].as_u64().unwrap());
    }
    assert_eq!(
        finals[0]["attempts"], 2,
        "the killed job ran again: {}",
        finals[0]
    );
    assert_eq!(finals[0]["metrics"]["attempt"], 2);
    let list: Value = c
        .get(format!("{base}/v1/jobs?limit=200"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(
        list["jobs"].as_array().unwrap().len(),
        ids.len(),
        "no job lost, none duplicated"
    );

    // Graceful stop by SIGTERM, then read the event log: exactly one end per job.
    let pid = child.child.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let status = child.child.wait().unwrap();
    assert!(status.success(), "clean exit on SIGTERM: {status}");
    let store = Store::open(&url, Duration::from_secs(3600)).await.unwrap();
    for (i, id) in ids.iter().enumerate() {
        let evs = store.events_after(id, 0).await.unwrap();
        let seqs: Vec<i64> = evs.iter().map(|e| e.seq).collect();
        assert_eq!(seqs, (1..=evs.len() as i64).collect::<Vec<_>>());
        let done = evs.iter().filter(|e| e.kind == "done").count();
        let succeeded = evs
            .iter()
            .filter(|e| e.kind == "status" && e.data.contains("\"succeeded\""))
            .count();
        assert_eq!((done, succeeded), (1, 1), "job {id}: {evs:?}");
        assert_eq!(evs.last().unwrap().kind, "done");
        let requeued = evs.iter().any(|e| e.data.contains("lease expired"));
        assert_eq!(requeued, i == 0, "only the killed job was re-queued ({id})");
    }
    store.close().await;
}
