//! The HTTP service against a real server on 127.0.0.1 with a real SQLite file (or PostgreSQL
//! with `LINESPLAT_TEST_DATABASE_URL`): the job lifecycle, SSE with replay, idempotency,
//! cancel, resume, limits, bad input, slow and hostile clients, a full disk, retention,
//! shutdown, and the OpenAPI contract (every route in the spec, every response in these tests
//! validated against the spec's schemas).
//! This file holds the calls the topic files share.

mod clips;
mod contract;
mod db_gone;
mod disk_full;
mod events;
mod idempotency;
mod input;
mod lifecycle;
mod memory;
mod slow_clients;
mod storage;

use crate::support::service::*;
use serde_json::{json, Value};
use std::time::Duration;

const T: Duration = Duration::from_secs(90);

/// Submits and checks the answer against the spec.
async fn submit(
    spec: &Spec,
    s: &TestServer,
    form: reqwest::multipart::Form,
    headers: &[(&str, &str)],
) -> (u16, reqwest::header::HeaderMap, Value) {
    let mut req = client().post(s.url("/v1/jobs")).multipart(form);
    for (k, v) in headers {
        req = req.header(*k, *v);
    }
    let (st, h, j) = call(spec, req, "POST", "/v1/jobs").await;
    (st, h, j.unwrap_or(Value::Null))
}

async fn get_job(spec: &Spec, s: &TestServer, id: &str) -> (u16, Value) {
    let (st, _, j) = call(
        spec,
        client().get(s.url(&format!("/v1/jobs/{id}"))),
        "GET",
        "/v1/jobs/{id}",
    )
    .await;
    (st, j.unwrap_or(Value::Null))
}

async fn events(s: &TestServer, id: &str, last: Option<i64>) -> Vec<Sse> {
    let mut req = client().get(s.url(&format!("/v1/jobs/{id}/events")));
    if let Some(l) = last {
        req = req.header("last-event-id", l.to_string());
    }
    let r = req.send().await.expect("events");
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "text/event-stream");
    read_sse(r, T, |e| e.event == "done").await.0
}

/// Checks each event's data against its schema in the spec.
fn check_events(spec: &Spec, evs: &[Sse]) {
    for e in evs {
        let name = match e.event.as_str() {
            "status" => "StatusEvent",
            "progress" => "ProgressEvent",
            "preview" => "PreviewEvent",
            "error" => "ErrorEvent",
            "done" => "DoneEvent",
            other => panic!("unknown event {other}"),
        };
        spec.validate(&spec.schema(name), &e.json(), &format!("event {}", e.event));
    }
}

async fn result(s: &TestServer, id: &str, query: &str, accept: Option<&str>) -> reqwest::Response {
    let mut req = client().get(s.url(&format!("/v1/jobs/{id}/result{query}")));
    if let Some(a) = accept {
        req = req.header("accept", a);
    }
    let r = req.send().await.expect("result");
    let ctype = r
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    spec().check(
        "GET",
        "/v1/jobs/{id}/result",
        r.status().as_u16(),
        &ctype,
        None,
    );
    r
}

/// A job that runs long enough to be caught running: 512 px, many strokes, a high cap.
fn long_job() -> (Vec<u8>, Value) {
    (
        png(512, 40, 99),
        json!({"iterations": 2000, "seed": 1, "time_limit": 30}),
    )
}
