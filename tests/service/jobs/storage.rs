//! Jobs over time: listing pages with a cursor and a status filter, deleting a job with its
//! files, retention sweeping old ones, a graceful shutdown handing a running job back, and
//! leases expiring into the queue while stale workers are fenced off.

use super::{get_job, long_job, submit, T};
use crate::support::service::*;
use serde_json::json;
use std::time::{Duration, Instant};

#[tokio::test]
async fn list_pages_with_a_cursor_and_filters_by_status() {
    let spec = Spec::load();
    let s = TestServer::start(|_| {}).await;
    let mut ids = Vec::new();
    for i in 0..3 {
        let (_, _, j) = submit(
            &spec,
            &s,
            form(Some(png(48, 1, i)), Some(&json!({"iterations": 0}))),
            &[("prefer", "wait=30")],
        )
        .await;
        ids.push(j["id"].as_str().unwrap().to_string());
    }
    let c = client();
    let (st, h, p1) = call(&spec, c.get(s.url("/v1/jobs?limit=2")), "GET", "/v1/jobs").await;
    assert_eq!(st, 200);
    let p1 = p1.unwrap();
    let got: Vec<&str> = p1["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(got, [ids[2].as_str(), ids[1].as_str()], "newest first");
    let cursor = p1["next_cursor"].as_str().unwrap();
    assert!(h["link"].to_str().unwrap().contains("rel=\"next\""));
    let (_, _, p2) = call(
        &spec,
        c.get(s.url(&format!("/v1/jobs?limit=2&cursor={cursor}"))),
        "GET",
        "/v1/jobs",
    )
    .await;
    let p2 = p2.unwrap();
    let got: Vec<&str> = p2["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(got, [ids[0].as_str()]);
    assert!(p2["next_cursor"].is_null());
    c.post(s.url(&format!("/v1/jobs/{}/cancel", ids[0])))
        .send()
        .await
        .unwrap();
    let (_, _, ok) = call(
        &spec,
        c.get(s.url("/v1/jobs?status=succeeded")),
        "GET",
        "/v1/jobs",
    )
    .await;
    assert_eq!(ok.unwrap()["jobs"].as_array().unwrap().len(), 3);
    let (_, _, none) = call(
        &spec,
        c.get(s.url("/v1/jobs?status=queued")),
        "GET",
        "/v1/jobs",
    )
    .await;
    assert_eq!(none.unwrap()["jobs"].as_array().unwrap().len(), 0);
    s.stop().await;
}

#[tokio::test]
async fn delete_removes_the_job_and_its_files_and_retention_sweeps_old_ones() {
    let spec = Spec::load();
    let s = TestServer::start(|c| {
        c.retention = Duration::from_millis(1500);
        c.sweep_every = Duration::from_millis(200);
    })
    .await;
    let c = client();
    let (_, _, a) = submit(
        &spec,
        &s,
        form(Some(png(48, 1, 11)), Some(&json!({"iterations": 0}))),
        &[("prefer", "wait=30")],
    )
    .await;
    let (_, _, b) = submit(
        &spec,
        &s,
        form(Some(png(48, 1, 12)), Some(&json!({"iterations": 0}))),
        &[("prefer", "wait=30")],
    )
    .await;
    let (aid, bid) = (a["id"].as_str().unwrap(), b["id"].as_str().unwrap());
    let blobs = s.dir.path().join("blobs/jobs");
    assert!(blobs.join(aid).join("result.svg").exists());
    let (st, _, _) = call(
        &spec,
        c.delete(s.url(&format!("/v1/jobs/{aid}"))),
        "DELETE",
        "/v1/jobs/{id}",
    )
    .await;
    assert_eq!(st, 204);
    assert!(!blobs.join(aid).exists(), "files removed");
    assert_eq!(get_job(&spec, &s, aid).await.0, 404);
    // b expires 1.5 s after it finished; the sweeper removes it.
    assert_eq!(get_job(&spec, &s, bid).await.0, 200);
    let t = Instant::now();
    // The sweeper removes the row, then the files.
    while get_job(&spec, &s, bid).await.0 != 404 || blobs.join(bid).exists() {
        assert!(t.elapsed() < Duration::from_secs(10), "not swept");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // Unreferenced directories (a crash between upload and commit) are swept once old.
    std::fs::create_dir_all(blobs.join("orphan-dir")).unwrap();
    std::fs::write(blobs.join("orphan-dir/input"), b"x").unwrap();
    let (expired, orphans) =
        linesplat::service::worker::sweep_once(&s.shared, Duration::ZERO).await;
    assert_eq!((expired, orphans), (0, 1));
    assert!(!blobs.join("orphan-dir").exists());
    s.stop().await;
}

#[tokio::test]
async fn graceful_shutdown_hands_a_running_job_back_and_a_restart_finishes_it() {
    let spec = Spec::load();
    let s = TestServer::start(|c| c.workers = 1).await;
    let (img, opts) = long_job();
    let (_, _, j) = submit(&spec, &s, form(Some(img), Some(&opts)), &[]).await;
    let id = j["id"].as_str().unwrap().to_string();
    let c = client();
    wait_job(&c, &s, &id, T, |v| v["progress"]["stage"] == "geometry").await;
    let stream = c
        .get(s.url(&format!("/v1/jobs/{id}/events")))
        .send()
        .await
        .unwrap();
    let reader = tokio::spawn(read_sse(stream, T, |e| e.event == "done"));
    let dir = s.stop().await;
    let (evs, _) = reader.await.unwrap();
    assert!(
        evs.iter().all(|e| e.event != "done"),
        "the stream closed at shutdown, not at done"
    );
    let seen = evs.last().unwrap().id.unwrap();
    // A new process picks it up; the released run did not use up an attempt.
    let s2 = TestServer::start_in(dir, |c| c.workers = 1).await;
    let r = c
        .get(s2.url(&format!("/v1/jobs/{id}/events")))
        .header("last-event-id", seen.to_string())
        .send()
        .await
        .unwrap();
    let (missed, _) = read_sse(r, T, |e| e.event == "status").await;
    let released = missed.iter().find(|e| e.event == "status").unwrap().json();
    assert_eq!(
        released["status"], "queued",
        "handed back at shutdown: {missed:?}"
    );
    assert_eq!(released["reason"], "released at shutdown");
    let q = get_job(&spec, &s2, &id).await.1;
    assert!(q["status"] == "queued" || q["status"] == "running", "{q}");
    let r = c
        .post(s2.url(&format!("/v1/jobs/{id}/cancel")))
        .send()
        .await
        .unwrap();
    assert!(r.status() == 200 || r.status() == 202);
    let done = wait_job(&c, &s2, &id, T, terminal).await;
    assert_eq!(done["status"], "canceled");
    assert!(done["attempts"].as_i64().unwrap() <= 1, "{done}");
    s2.stop().await;
}

#[tokio::test]
async fn leases_expire_into_the_queue_then_fail_and_stale_workers_are_fenced_off() {
    use linesplat::service::store::{Finish, Heartbeat, NewJob, Store};
    let dir = tempfile::tempdir().unwrap();
    let url = db_url(dir.path()).await;
    let store = Store::open(&url, Duration::from_secs(60)).await.unwrap();
    let new = NewJob {
        id: "0190a000-0000-7000-8000-00000000000a".into(),
        options: "{}".into(),
        input_format: "png".into(),
        input_bytes: 1,
        width: 1,
        height: 1,
        has_init: false,
        max_attempts: 2,
        idempotency_key: None,
        request_hash: "h".into(),
        owner: None,
        webhook_url: None,
        clip: None,
    };
    store.insert(&new).await.unwrap();
    let lease = Duration::from_millis(50);
    // Attempt 1: the worker dies (no heartbeat); the lease expires; the job is queued again.
    let (row, _) = store.claim("w1", lease).await.unwrap().unwrap();
    assert_eq!((row.status.as_str(), row.attempts), ("running", 1));
    assert!(
        store.claim("w9", lease).await.unwrap().is_none(),
        "one claim at a time"
    );
    assert!(
        store.expire_leases().await.unwrap().is_empty(),
        "not expired yet"
    );
    tokio::time::sleep(Duration::from_millis(80)).await;
    let evs = store.expire_leases().await.unwrap();
    assert_eq!(evs.len(), 1);
    assert!(evs[0].data.contains("lease expired"), "{}", evs[0].data);
    assert_eq!(store.job(&new.id).await.unwrap().unwrap().status, "queued");
    // The first worker wakes up: its heartbeat and its result are refused.
    assert_eq!(
        store.heartbeat(&new.id, "w1", lease).await.unwrap(),
        Heartbeat::Lost
    );
    let ok = Finish::Succeeded {
        metrics: "{}".into(),
        results: "[\"svg\"]".into(),
    };
    assert!(store.finish(&new.id, "w1", &ok).await.unwrap().is_none());
    // Attempt 2 renews its lease, then dies too: the attempts are used up.
    let (row, _) = store.claim("w2", lease).await.unwrap().unwrap();
    assert_eq!(row.attempts, 2);
    assert_eq!(
        store.heartbeat(&new.id, "w2", lease).await.unwrap(),
        Heartbeat::Renewed {
            cancel_requested: false
        }
    );
    tokio::time::sleep(Duration::from_millis(80)).await;
    let evs = store.expire_leases().await.unwrap();
    let kinds: Vec<&str> = evs.iter().map(|e| e.kind.as_str()).collect();
    assert_eq!(kinds, ["error", "status", "done"]);
    let row = store.job(&new.id).await.unwrap().unwrap();
    assert_eq!(row.status, "failed");
    assert_eq!(row.error_code.as_deref(), Some("attempts_exhausted"));
    assert!(row.error_detail.unwrap().contains("attempt 2 of 2"));
    assert!(
        store.finish(&new.id, "w2", &ok).await.unwrap().is_none(),
        "ended exactly once"
    );
    let done = store
        .events_after(&new.id, 0)
        .await
        .unwrap()
        .iter()
        .filter(|e| e.kind == "done")
        .count();
    assert_eq!(done, 1);
    store.close().await;
}
