//! The event stream: Last-Event-ID replays what was missed, across a restart too, and
//! keep-alive comments flow while a job waits.

use super::{events, long_job, submit, T};
use crate::support::service::*;
use serde_json::json;
use std::time::Duration;

#[tokio::test]
async fn last_event_id_replays_what_was_missed_even_after_a_restart() {
    let spec = Spec::load();
    let s = TestServer::start(|_| {}).await;
    let (_, _, job) = submit(
        &spec,
        &s,
        form(Some(png(80, 3, 6)), Some(&json!({"iterations": 12}))),
        &[],
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    // Read the first three events, then drop the connection.
    let r = client()
        .get(s.url(&format!("/v1/jobs/{id}/events")))
        .send()
        .await
        .unwrap();
    let (head, _) = read_sse(r, T, |e| e.id == Some(3)).await;
    assert_eq!(head.len(), 3);
    let full = events(&s, &id, None).await;
    let rest = events(&s, &id, Some(3)).await;
    assert_eq!(
        rest,
        full[3..].to_vec(),
        "replay from 3 is exactly the rest"
    );
    assert_eq!(head, full[..3].to_vec());
    // Persisted: a new process over the same database replays the same events.
    let dir = s.stop().await;
    let s2 = TestServer::start_in(dir, |_| {}).await;
    let again = events(&s2, &id, Some(1)).await;
    assert_eq!(again, full[1..].to_vec());
    let r = client()
        .get(s2.url(&format!("/v1/jobs/{id}/events")))
        .header("last-event-id", "x")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    s2.stop().await;
}

#[tokio::test]
async fn keep_alive_comments_while_a_job_waits() {
    let spec = Spec::load();
    let s = TestServer::start(|c| {
        c.workers = 1;
        c.keepalive = Duration::from_millis(200);
    })
    .await;
    let (img, opts) = long_job();
    let (_, _, a) = submit(&spec, &s, form(Some(img), Some(&opts)), &[]).await;
    let (_, _, b) = submit(
        &spec,
        &s,
        form(Some(png(64, 1, 7)), Some(&json!({"iterations": 0}))),
        &[],
    )
    .await;
    let bid = b["id"].as_str().unwrap();
    let r = client()
        .get(s.url(&format!("/v1/jobs/{bid}/events")))
        .send()
        .await
        .unwrap();
    let (evs, comments) = read_sse(r, Duration::from_millis(900), |_| false).await;
    assert_eq!(
        evs.len(),
        1,
        "only the queued status while it waits: {evs:?}"
    );
    assert!(comments >= 2, "{comments} keep-alive comments");
    let c = client();
    c.delete(s.url(&format!("/v1/jobs/{}", a["id"].as_str().unwrap())))
        .send()
        .await
        .unwrap();
    s.stop().await;
}
