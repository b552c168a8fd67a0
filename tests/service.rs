//! The HTTP service against a real server on 127.0.0.1 with a real SQLite file: the job
//! lifecycle, SSE with replay, idempotency, cancel, resume, limits, bad input, retention,
//! shutdown, and the OpenAPI contract (every route in the spec, every response in these tests
//! validated against the spec's schemas).

#[path = "support/service.rs"]
mod support;

use linesplat::engine::export::{read_drawing, to_json};
use linesplat::service::http::routes;
use linesplat::service::problem::Code;
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use support::*;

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

#[tokio::test]
async fn submit_stream_to_done_then_fetch_svg_and_json() {
    let spec = Spec::load();
    let s = TestServer::start(|_| {}).await;
    let opts = json!({"iterations": 15, "seed": 42});
    let (st, h, job) = submit(&spec, &s, form(Some(png(96, 3, 1)), Some(&opts)), &[]).await;
    assert_eq!(st, 202, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    assert_eq!(h["location"], format!("/v1/jobs/{id}"));
    assert_eq!(job["status"], "queued");
    assert_eq!(job["options"]["seed"], 42);
    assert_eq!(job["options"]["iterations"], 15);
    assert_eq!(job["input"]["width"], 96);

    let evs = events(&s, &id, None).await;
    check_events(&spec, &evs);
    let ids: Vec<i64> = evs.iter().map(|e| e.id.unwrap()).collect();
    assert_eq!(
        ids,
        (1..=evs.len() as i64).collect::<Vec<_>>(),
        "ids 1, 2, ..."
    );
    assert_eq!(evs[0].event, "status");
    assert_eq!(evs[0].json()["status"], "queued");
    assert_eq!(evs[1].json()["status"], "running");
    let progress: Vec<Value> = evs
        .iter()
        .filter(|e| e.event == "progress")
        .map(Sse::json)
        .collect();
    assert!(progress.len() >= 2, "{progress:?}");
    assert_eq!(progress[0]["stage"], "init");
    let last = progress.last().unwrap();
    assert_eq!(last["stage"], "geometry");
    assert_eq!(
        last["iteration"], 15,
        "the last iteration is always reported"
    );
    let done = evs.last().unwrap();
    assert_eq!(done.event, "done");
    assert_eq!(done.json()["status"], "succeeded");
    assert!(evs
        .iter()
        .any(|e| e.event == "preview" && e.json()["svg"].as_str().unwrap().contains("<svg")));

    let (st, job) = get_job(&spec, &s, &id).await;
    assert_eq!(st, 200);
    assert_eq!(job["status"], "succeeded");
    assert_eq!(job["attempts"], 1);
    assert_eq!(job["metrics"]["iterations"]["geometry"], 15);
    assert!(job["metrics"]["psnr"].as_f64().unwrap() > 15.0, "{job}");
    let strokes = job["metrics"]["strokes"].as_u64().unwrap();
    assert!(strokes >= 1);

    let svg = result(&s, &id, "?format=svg", None).await;
    assert_eq!(svg.headers()["content-type"], "image/svg+xml");
    let svg = svg.bytes().await.unwrap();
    let from_svg = read_drawing(&svg).expect("our SVG parses");
    let json = result(&s, &id, "", Some("application/json")).await;
    assert_eq!(json.headers()["content-type"], "application/json");
    let json = json.bytes().await.unwrap();
    let from_json = read_drawing(&json).expect("our JSON parses");
    assert_eq!(from_json.strokes.len() as u64, strokes);
    assert_eq!((from_json.width, from_json.height), (96, 96));
    assert_eq!(
        from_svg, from_json,
        "SVG metadata and JSON hold the same drawing"
    );
    // A clean drawing has no brush atlas.
    let (st, _, p) = call(
        &spec,
        client().get(s.url(&format!("/v1/jobs/{id}/result?format=brush"))),
        "GET",
        "/v1/jobs/{id}/result",
    )
    .await;
    assert_eq!(
        (st, p.unwrap()["code"].as_str().unwrap()),
        (404, "result_not_stored")
    );
    let (st, _, _) = call(
        &spec,
        client()
            .get(s.url(&format!("/v1/jobs/{id}/result")))
            .header("accept", "text/html"),
        "GET",
        "/v1/jobs/{id}/result",
    )
    .await;
    assert_eq!(st, 406);
    s.stop().await;
}

#[tokio::test]
async fn idempotency_key_same_body_same_job_other_body_422() {
    let spec = Spec::load();
    let s = TestServer::start(|_| {}).await;
    let img = png(64, 2, 2);
    let opts = json!({"iterations": 0});
    let key = [("idempotency-key", "order-17")];
    let (st, _, a) = submit(&spec, &s, form(Some(img.clone()), Some(&opts)), &key).await;
    assert_eq!(st, 202);
    let (st, h, b) = submit(&spec, &s, form(Some(img.clone()), Some(&opts)), &key).await;
    assert_eq!(st, 202);
    assert_eq!(a["id"], b["id"]);
    assert_eq!(h["idempotent-replayed"], "true");
    let other = json!({"iterations": 1});
    let (st, _, p) = submit(&spec, &s, form(Some(img.clone()), Some(&other)), &key).await;
    assert_eq!(
        (st, p["code"].as_str().unwrap()),
        (422, "idempotency_key_reused")
    );
    // Without the key, the same body is a new job.
    let (_, _, c) = submit(&spec, &s, form(Some(img.clone()), Some(&opts)), &[]).await;
    assert_ne!(a["id"], c["id"]);
    let (st, _, p) = submit(
        &spec,
        &s,
        form(Some(img), Some(&opts)),
        &[("idempotency-key", "")],
    )
    .await;
    assert_eq!(
        (st, p["code"].as_str().unwrap()),
        (400, "invalid_idempotency_key")
    );
    let list: Value = client()
        .get(s.url("/v1/jobs"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(
        list["jobs"].as_array().unwrap().len(),
        2,
        "two jobs, not three"
    );
    s.stop().await;
}

#[tokio::test]
async fn cancel_a_queued_and_a_running_job() {
    let spec = Spec::load();
    let s = TestServer::start(|c| c.workers = 1).await;
    let (img, opts) = long_job();
    // Prefer: wait=1 on a job that takes longer: 202 after about a second.
    let t = Instant::now();
    let (st, h, running) = submit(
        &spec,
        &s,
        form(Some(img), Some(&opts)),
        &[("prefer", "wait=1")],
    )
    .await;
    assert_eq!(st, 202, "{running}");
    assert_eq!(h["preference-applied"], "wait=1");
    assert!(
        t.elapsed() >= Duration::from_millis(900),
        "{:?}",
        t.elapsed()
    );
    assert_ne!(running["status"], "succeeded");
    let (_, _, queued) = submit(
        &spec,
        &s,
        form(Some(png(64, 2, 3)), Some(&json!({"iterations": 1}))),
        &[],
    )
    .await;
    let rid = running["id"].as_str().unwrap().to_string();
    let qid = queued["id"].as_str().unwrap().to_string();
    let c = client();
    // Wait until the first job is fitting.
    wait_job(&c, &s, &rid, T, |v| v["progress"]["stage"] == "geometry").await;
    let (st, _, q) = call(
        &spec,
        c.post(s.url(&format!("/v1/jobs/{qid}/cancel"))),
        "POST",
        "/v1/jobs/{id}/cancel",
    )
    .await;
    let q = q.unwrap();
    assert_eq!((st, q["status"].as_str().unwrap()), (200, "canceled"));
    let t0 = Instant::now();
    let (st, _, r) = call(
        &spec,
        c.post(s.url(&format!("/v1/jobs/{rid}/cancel"))),
        "POST",
        "/v1/jobs/{id}/cancel",
    )
    .await;
    let r = r.unwrap();
    assert_eq!(st, 202, "{r}");
    assert_eq!(r["cancel_requested"], true);
    let done = wait_job(&c, &s, &rid, T, terminal).await;
    let took = t0.elapsed();
    assert_eq!(done["status"], "canceled", "{done}");
    assert!(took < Duration::from_secs(10), "cancel took {took:?}");
    assert_eq!(done["metrics"]["stopped"], "canceled");
    // The fit stopped at the next iteration: a few past the last progress the 202 showed
    // (progress is persisted every 20 ms here, an iteration of this job takes longer).
    let at_cancel = r["progress"]["iteration"].as_u64().unwrap();
    let it = done["metrics"]["iterations"]["geometry"].as_u64().unwrap();
    assert!(
        it <= at_cancel + 10,
        "stopped after {it} iterations; {at_cancel} when canceled"
    );
    // The canceled jobs have no results; canceling again is fine, a finished job is 409.
    let (st, _, p) = call(
        &spec,
        c.get(s.url(&format!("/v1/jobs/{rid}/result"))),
        "GET",
        "/v1/jobs/{id}/result",
    )
    .await;
    assert_eq!(
        (st, p.unwrap()["code"].as_str().unwrap()),
        (409, "job_not_succeeded")
    );
    let (st, _, _) = call(
        &spec,
        c.post(s.url(&format!("/v1/jobs/{qid}/cancel"))),
        "POST",
        "/v1/jobs/{id}/cancel",
    )
    .await;
    assert_eq!(st, 200);
    let evs = events(&s, &qid, None).await;
    let kinds: Vec<&str> = evs.iter().map(|e| e.event.as_str()).collect();
    assert_eq!(
        kinds,
        ["status", "status", "done"],
        "the queued job never ran"
    );
    let (_, _, f) = submit(
        &spec,
        &s,
        form(Some(png(64, 2, 4)), Some(&json!({"iterations": 0}))),
        &[("prefer", "wait=30")],
    )
    .await;
    assert_eq!(f["status"], "succeeded");
    let fid = f["id"].as_str().unwrap();
    let (st, _, p) = call(
        &spec,
        c.post(s.url(&format!("/v1/jobs/{fid}/cancel"))),
        "POST",
        "/v1/jobs/{id}/cancel",
    )
    .await;
    assert_eq!(
        (st, p.unwrap()["code"].as_str().unwrap()),
        (409, "job_already_finished")
    );
    s.stop().await;
}

#[tokio::test]
async fn resume_from_a_finished_job_keeps_frozen_strokes() {
    let spec = Spec::load();
    let s = TestServer::start(|_| {}).await;
    let c = client();
    let img = png(96, 4, 5);
    let (st, _, a) = submit(
        &spec,
        &s,
        form(Some(img.clone()), Some(&json!({"iterations": 10}))),
        &[("prefer", "wait=60")],
    )
    .await;
    assert_eq!(
        (st, a["status"].as_str().unwrap()),
        (200, "succeeded"),
        "{a}"
    );
    let aid = a["id"].as_str().unwrap().to_string();
    let first = read_drawing(
        &result(&s, &aid, "?format=json", None)
            .await
            .bytes()
            .await
            .unwrap(),
    )
    .unwrap();
    assert!(first.strokes.len() >= 2, "{} strokes", first.strokes.len());
    let frozen = first.strokes[0].id;
    let moving = first.strokes[1].id;

    // Resume from the job (no file: its image is reused), one stroke frozen.
    let opts = json!({"init": {"job": aid}, "frozen_strokes": [frozen], "iterations": 25, "freeze": "width"});
    let (st, _, b) = submit(&spec, &s, form(None, Some(&opts)), &[("prefer", "wait=60")]).await;
    assert_eq!(
        (st, b["status"].as_str().unwrap()),
        (200, "succeeded"),
        "{b}"
    );
    assert_eq!(b["options"]["init"]["source"], "job");
    assert_eq!(b["options"]["init"]["job"], aid.as_str());
    assert!(
        b["metrics"]["init"].is_null(),
        "no initialisation when resuming"
    );
    let bid = b["id"].as_str().unwrap();
    let second = read_drawing(
        &result(&s, bid, "?format=json", None)
            .await
            .bytes()
            .await
            .unwrap(),
    )
    .unwrap();
    let before = first.strokes.iter().find(|x| x.id == frozen).unwrap();
    let after = second
        .strokes
        .iter()
        .find(|x| x.id == frozen)
        .expect("frozen stroke kept");
    assert_eq!(
        before.points, after.points,
        "frozen stroke's points unchanged"
    );
    assert_eq!(before.width, after.width, "frozen stroke's width unchanged");
    let m0 = first.strokes.iter().find(|x| x.id == moving).unwrap();
    if let Some(m1) = second.strokes.iter().find(|x| x.id == moving) {
        assert_ne!(m0.points, m1.points, "an unfrozen stroke kept fitting");
        assert_eq!(m0.width, m1.width, "widths frozen for all");
    }

    // Resume from an edited drawing sent as the init part (our SVG, one stroke moved).
    let mut edited = first.clone();
    for p in &mut edited.strokes[1].points {
        p.x += 2.0;
    }
    let svg = linesplat::engine::export::to_svg(&edited);
    let f = form(
        Some(img.clone()),
        Some(&json!({"iterations": 5, "frozen_strokes": [moving], "relayout_every": 3})),
    )
    .part(
        "init",
        reqwest::multipart::Part::text(svg)
            .file_name("edit.svg")
            .mime_str("image/svg+xml")
            .unwrap(),
    );
    let (st, _, e) = submit(&spec, &s, f, &[("prefer", "wait=60")]).await;
    assert_eq!(
        (st, e["status"].as_str().unwrap()),
        (200, "succeeded"),
        "{e}"
    );
    assert_eq!(e["options"]["init"]["source"], "drawing");
    assert_eq!(e["options"]["relayout_every"], 3);
    let third = read_drawing(
        &result(&s, e["id"].as_str().unwrap(), "?format=json", None)
            .await
            .bytes()
            .await
            .unwrap(),
    )
    .unwrap();
    let kept = third
        .strokes
        .iter()
        .find(|x| x.id == moving)
        .expect("edited stroke kept");
    assert_eq!(
        kept.points, edited.strokes[1].points,
        "the edit is held fixed"
    );

    // Resume problems are 422 invalid_init.
    let mut huge = third.clone();
    huge.strokes[0].width = vec![1e6];
    let huge: Value = serde_json::from_str(&to_json(&huge)).unwrap();
    for (o, why) in [
        (
            json!({"init": {"job": "0190a000-0000-7000-8000-000000000000"}}),
            "unknown job",
        ),
        (
            json!({"init": {"drawing": {"format": "nope"}}}),
            "bad drawing",
        ),
        (
            json!({"init": {"job": aid}, "frozen_strokes": [987654]}),
            "unknown stroke",
        ),
    ] {
        let (st, _, p) = submit(&spec, &s, form(None, Some(&o)), &[]).await;
        assert_eq!(
            (st, p["code"].as_str().unwrap()),
            (422, "invalid_init"),
            "{why}: {p}"
        );
    }
    // A start drawing whose expansion would not fit in memory is refused at submission.
    let (st, _, p) = submit(
        &spec,
        &s,
        form(Some(img.clone()), Some(&json!({"init": {"drawing": huge}}))),
        &[],
    )
    .await;
    assert_eq!(
        (st, p["code"].as_str().unwrap()),
        (422, "invalid_init"),
        "huge stroke: {p}"
    );
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("would expand to about"),
        "{p}"
    );
    let (st, _, p) = submit(
        &spec,
        &s,
        form(Some(png(64, 1, 1)), Some(&json!({"init": {"job": aid}}))),
        &[],
    )
    .await;
    assert_eq!(
        (st, p["code"].as_str().unwrap()),
        (422, "invalid_init"),
        "size mismatch: {p}"
    );
    drop(c);
    s.stop().await;
}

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

#[tokio::test]
async fn limits_answer_with_their_status_and_code() {
    let spec = Spec::load();
    let small = png(64, 2, 8);
    // Upload bytes.
    let s = TestServer::start(|c| c.max_upload_bytes = 1500).await;
    let big = png(256, 30, 9);
    assert!(big.len() > 1500);
    let (st, _, p) = submit(&spec, &s, form(Some(big), None), &[]).await;
    assert_eq!(
        (st, p["code"].as_str().unwrap()),
        (413, "payload_too_large")
    );
    s.stop().await;
    // Pixels and sides, from the header.
    let s = TestServer::start(|c| {
        c.input_limits.max_pixels = 4000;
        c.formats = vec!["png".into()];
        c.max_iterations = 5;
        c.max_job_time = Duration::from_secs(10);
    })
    .await;
    let (st, _, p) = submit(&spec, &s, form(Some(small.clone()), None), &[]).await;
    assert_eq!(
        (st, p["code"].as_str().unwrap()),
        (413, "image_too_large"),
        "64x64 > 4000 px"
    );
    // Formats.
    let mut bmp = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageLuma8(image::GrayImage::from_pixel(32, 32, image::Luma([255])))
        .write_to(&mut bmp, image::ImageFormat::Bmp)
        .unwrap();
    let (st, _, p) = submit(&spec, &s, form(Some(bmp.into_inner()), None), &[]).await;
    assert_eq!(
        (st, p["code"].as_str().unwrap()),
        (415, "unsupported_image_format")
    );
    // Per-job iterations and time.
    let tiny = png(32, 1, 1);
    let (st, _, p) = submit(
        &spec,
        &s,
        form(Some(tiny.clone()), Some(&json!({"iterations": 6}))),
        &[],
    )
    .await;
    assert_eq!((st, p["code"].as_str().unwrap()), (422, "limit_exceeded"));
    let (st, _, p) = submit(
        &spec,
        &s,
        form(Some(tiny.clone()), Some(&json!({"time_limit": 11}))),
        &[],
    )
    .await;
    assert_eq!((st, p["code"].as_str().unwrap()), (422, "limit_exceeded"));
    let (st, _, ok) = submit(
        &spec,
        &s,
        form(Some(tiny), Some(&json!({"iterations": 5}))),
        &[],
    )
    .await;
    assert_eq!(st, 202, "{ok}");
    assert_eq!(
        ok["options"]["time_limit"], 10.0,
        "the per-job time limit is the default"
    );
    s.stop().await;
    // Queue length.
    let s = TestServer::start(|c| c.max_queue = 0).await;
    let (st, h, p) = submit(&spec, &s, form(Some(small.clone()), None), &[]).await;
    assert_eq!((st, p["code"].as_str().unwrap()), (503, "queue_full"));
    assert!(h["retry-after"].to_str().unwrap().parse::<u64>().unwrap() >= 1);
    s.stop().await;
    // Rate.
    let s = TestServer::start(|c| c.rate_limit = 2).await;
    let o = json!({"iterations": 0});
    for _ in 0..2 {
        let (st, _, _) = submit(&spec, &s, form(Some(small.clone()), Some(&o)), &[]).await;
        assert_eq!(st, 202);
    }
    let (st, h, p) = submit(&spec, &s, form(Some(small.clone()), Some(&o)), &[]).await;
    assert_eq!((st, p["code"].as_str().unwrap()), (429, "rate_limited"));
    let wait: u64 = h["retry-after"].to_str().unwrap().parse().unwrap();
    assert!((1..=30).contains(&wait), "Retry-After {wait}");
    s.stop().await;
}

#[tokio::test]
async fn bad_input_gets_its_problem_code_and_the_server_keeps_serving() {
    let spec = Spec::load();
    let s = TestServer::start(|_| {}).await;
    let c = client();
    let good = png(64, 2, 10);
    let text_as_png = reqwest::multipart::Form::new().part(
        "file",
        reqwest::multipart::Part::bytes(b"hello, I am not a picture".to_vec())
            .file_name("a.png")
            .mime_str("image/png")
            .unwrap(),
    );
    let cases: Vec<(&str, reqwest::multipart::Form, u16, &str)> = vec![
        (
            "zero bytes",
            form(Some(Vec::new()), None),
            422,
            "empty_file",
        ),
        (
            "truncated PNG",
            form(Some(good[..good.len() / 2].to_vec()), None),
            422,
            "image_undecodable",
        ),
        (
            "text with an image content type",
            text_as_png,
            415,
            "unsupported_image_format",
        ),
        (
            "PNG header claiming 100000x100000",
            form(Some(png_header(100_000, 100_000)), None),
            413,
            "image_too_large",
        ),
        (
            "invalid options JSON",
            form(Some(good.clone()), None).part(
                "options",
                reqwest::multipart::Part::text("{\"iterations\": "),
            ),
            400,
            "options_not_json",
        ),
        (
            "options of the wrong shape",
            form(Some(good.clone()), Some(&json!({"iterations": "many"}))),
            422,
            "invalid_options",
        ),
        (
            "unknown option",
            form(Some(good.clone()), Some(&json!({"colour": "red"}))),
            422,
            "invalid_options",
        ),
        ("no file", form(None, Some(&json!({}))), 422, "missing_file"),
        (
            "unknown part",
            form(Some(good.clone()), None).text("extra", "1"),
            422,
            "unknown_part",
        ),
    ];
    for (what, f, status, code) in cases {
        let (st, _, p) = submit(&spec, &s, f, &[]).await;
        assert_eq!(
            (st, p["code"].as_str().unwrap_or("")),
            (status, code),
            "{what}: {p}"
        );
        let h = c.get(s.url("/healthz")).send().await.unwrap();
        assert_eq!(h.status(), 200, "still serving after {what}");
    }
    // Broken multipart and a body that is not multipart.
    let (st, _, p) = call(
        &spec,
        c.post(s.url("/v1/jobs"))
            .header("content-type", "multipart/form-data; boundary=XYZ")
            .body("--XYZ\r\nContent-Disposition: form-data; name=\"file\"\r\n\r\nabc"),
        "POST",
        "/v1/jobs",
    )
    .await;
    assert_eq!(
        (st, p.unwrap()["code"].as_str().unwrap()),
        (400, "malformed_multipart")
    );
    let (st, _, p) = call(
        &spec,
        c.post(s.url("/v1/jobs"))
            .header("content-type", "multipart/form-data")
            .body("x"),
        "POST",
        "/v1/jobs",
    )
    .await;
    assert_eq!(
        (st, p.unwrap()["code"].as_str().unwrap()),
        (400, "malformed_multipart"),
        "no boundary"
    );
    let (st, _, p) = call(
        &spec,
        c.post(s.url("/v1/jobs"))
            .header("content-type", "image/png")
            .body(good.clone()),
        "POST",
        "/v1/jobs",
    )
    .await;
    assert_eq!(
        (st, p.unwrap()["code"].as_str().unwrap()),
        (415, "unsupported_media_type")
    );
    // Unknown job ids, well-formed or not, on every job route.
    for id in ["0190a000-0000-7000-8000-000000000000", "not-a-job"] {
        for (m, tail, tpl) in [
            ("GET", "", "/v1/jobs/{id}"),
            ("DELETE", "", "/v1/jobs/{id}"),
            ("GET", "/events", "/v1/jobs/{id}/events"),
            ("GET", "/result", "/v1/jobs/{id}/result"),
            ("POST", "/cancel", "/v1/jobs/{id}/cancel"),
        ] {
            let url = s.url(&format!("/v1/jobs/{id}{tail}"));
            let req = match m {
                "GET" => c.get(url),
                "DELETE" => c.delete(url),
                _ => c.post(url),
            };
            let (st, _, p) = call(&spec, req, m, tpl).await;
            assert_eq!(
                (st, p.unwrap()["code"].as_str().unwrap()),
                (404, "job_not_found"),
                "{m} {tpl} {id}"
            );
        }
    }
    let (st, _, p) = call(
        &spec,
        c.get(s.url("/v1/jobs?status=lost")),
        "GET",
        "/v1/jobs",
    )
    .await;
    assert_eq!(
        (st, p.unwrap()["code"].as_str().unwrap()),
        (400, "invalid_query")
    );
    let (st, _, p) = call(&spec, c.get(s.url("/v1/jobs?limit=0")), "GET", "/v1/jobs").await;
    assert_eq!(
        (st, p.unwrap()["code"].as_str().unwrap()),
        (400, "invalid_query")
    );
    // Unknown routes and methods are problems too.
    let r = c.get(s.url("/v2/nothing")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let r = c.put(s.url("/v1/jobs")).send().await.unwrap();
    assert_eq!(r.status(), 405);
    assert_eq!(
        r.json::<Value>().await.unwrap()["code"],
        "method_not_allowed"
    );
    // And a good job still runs to the end.
    let (st, _, j) = submit(
        &spec,
        &s,
        form(Some(good), Some(&json!({"iterations": 3}))),
        &[("prefer", "wait=60")],
    )
    .await;
    assert_eq!(
        (st, j["status"].as_str().unwrap()),
        (200, "succeeded"),
        "{j}"
    );
    s.stop().await;
}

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
async fn health_readiness_metrics_and_the_served_spec() {
    let spec = Spec::load();
    let s = TestServer::start(|_| {}).await;
    let c = client();
    let (st, _, h) = call(&spec, c.get(s.url("/healthz")), "GET", "/healthz").await;
    assert_eq!((st, h.unwrap()["status"].as_str().unwrap()), (200, "ok"));
    let (st, _, r) = call(&spec, c.get(s.url("/readyz")), "GET", "/readyz").await;
    assert_eq!((st, r.unwrap()["renderer"].as_str().unwrap()), (200, "cpu"));
    let (_, _, j) = submit(
        &spec,
        &s,
        form(Some(png(48, 1, 13)), Some(&json!({"iterations": 4}))),
        &[("prefer", "wait=30")],
    )
    .await;
    assert_eq!(j["status"], "succeeded");
    let m = c.get(s.url("/metrics")).send().await.unwrap();
    assert!(m.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/plain"));
    let text = m.text().await.unwrap();
    for line in [
        "linesplat_jobs{state=\"succeeded\"} 1",
        "linesplat_queue_depth 0",
        "linesplat_job_duration_seconds_count 1",
        "linesplat_jobs_submitted_total 1",
        "linesplat_jobs_finished_total{status=\"succeeded\"} 1",
    ] {
        assert!(
            text.lines().any(|l| l == line),
            "{line:?} missing in\n{text}"
        );
    }
    let iters = text
        .lines()
        .find(|l| l.starts_with("linesplat_iteration_duration_seconds_count "))
        .and_then(|l| l.split(' ').nth(1))
        .and_then(|n| n.parse::<u64>().ok())
        .unwrap();
    assert_eq!(iters, 4, "one observation per fitting iteration");
    let y = c
        .get(s.url("/openapi.yaml"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert_eq!(
        y,
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml")).unwrap()
    );
    s.stop().await;
}

#[test]
fn every_route_is_in_the_spec_and_every_problem_code_too() {
    let spec = Spec::load();
    let paths = spec.doc["paths"].as_object().unwrap();
    let mut in_spec = std::collections::BTreeSet::new();
    for (p, item) in paths {
        for m in ["get", "post", "put", "delete", "patch"] {
            if item.get(m).is_some() {
                in_spec.insert((m.to_ascii_uppercase(), p.clone()));
            }
        }
    }
    let served: std::collections::BTreeSet<(String, String)> = routes()
        .into_iter()
        .map(|(m, p)| (m.to_string(), p.to_string()))
        .collect();
    assert_eq!(
        served, in_spec,
        "router and openapi.yaml list the same operations"
    );
    let codes: Vec<&str> = spec.doc["components"]["schemas"]["Problem"]["properties"]["code"]
        ["enum"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let ours: Vec<&str> = Code::ALL.iter().map(|c| c.as_str()).collect();
    assert_eq!(codes, ours, "problem codes in the spec");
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

#[tokio::test]
async fn two_submissions_racing_with_one_idempotency_key_make_one_job() {
    use linesplat::service::store::{Inserted, NewJob, Store};
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&db_url(dir.path()).await, Duration::from_secs(60))
        .await
        .unwrap();
    let job = |n: u8| NewJob {
        id: format!("0190a000-0000-7000-8000-0000000000{n:02x}"),
        options: "{}".into(),
        input_format: "png".into(),
        input_bytes: 1,
        width: 1,
        height: 1,
        has_init: false,
        max_attempts: 1,
        idempotency_key: Some("race".into()),
        request_hash: "h".into(),
        owner: Some("k1".into()),
        webhook_url: None,
    };
    for round in 0..5u8 {
        let (a, b) = (job(2 * round + 1), job(2 * round + 2));
        let (a, b) = (
            NewJob {
                idempotency_key: Some(format!("race-{round}")),
                ..a
            },
            NewJob {
                idempotency_key: Some(format!("race-{round}")),
                ..b
            },
        );
        let (ra, rb) = tokio::join!(store.insert(&a), store.insert(&b));
        let (ra, rb) = (ra.expect("no error"), rb.expect("no error"));
        let winner = match (&ra, &rb) {
            (Inserted::New(_), Inserted::KeyTaken(row)) => {
                assert_eq!(row.id, a.id);
                &a.id
            }
            (Inserted::KeyTaken(row), Inserted::New(_)) => {
                assert_eq!(row.id, b.id);
                &b.id
            }
            other => panic!("round {round}: expected one new job and one replay: {other:?}"),
        };
        assert!(store.exists(winner).await.unwrap());
    }
    // The same key under another owner is another job.
    let other = NewJob {
        owner: Some("k2".into()),
        idempotency_key: Some("race-0".into()),
        ..job(0xee)
    };
    assert!(matches!(
        store.insert(&other).await.unwrap(),
        Inserted::New(_)
    ));
    store.close().await;
}

#[test]
fn serve_refuses_an_unusable_blob_url_at_start_up() {
    let dir = tempfile::tempdir().unwrap();
    let s3 = if cfg!(feature = "s3") {
        ("s3://", "no bucket")
    } else {
        ("s3://bucket/prefix", "rebuild with --features s3")
    };
    for (url, want) in [("gs://bucket/x", "unsupported scheme"), s3] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_linesplat"))
            .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
            .arg(dir.path())
            .args(["--blob-url", url])
            .output()
            .expect("run linesplat serve");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{url}: {err}");
        assert!(
            err.contains(&format!("--blob-url {url}: ")) && err.contains(want),
            "{url}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
}
