//! A job's life through the HTTP API: submitted, streamed to done and fetched as SVG and
//! JSON; cancelled while queued and while running; resumed from a finished job with its
//! frozen strokes kept; its input fetched back as uploaded.

use super::{check_events, events, get_job, long_job, result, submit, T};
use crate::support::service::*;
use linesplat::engine::export::{read_drawing, to_json};
use serde_json::{json, Value};
use std::time::{Duration, Instant};

#[tokio::test]
async fn submit_stream_to_done_then_fetch_svg_and_json() {
    let spec = Spec::load();
    let s = TestServer::start(|_| {}).await;
    let opts = json!({"iterations": 15, "seed": 42});
    let (st, h, job) = submit(&spec, &s, form(Some(png(96, 3, 1)), Some(&opts)), &[]).await;
    assert_eq!(st, 202, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    assert_eq!(h["location"], format!("/v1/jobs/{id}"));
    // A worker may claim the job between the commit and the reply's read of the row (seen on
    // PostgreSQL, whose NOTIFY wakes a worker at once); the event log below holds the order.
    assert!(
        job["status"] == "queued" || job["status"] == "running",
        "{job}"
    );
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
async fn the_input_of_a_job_comes_back_as_uploaded() {
    let spec = Spec::load();
    let s = TestServer::start(|_| {}).await;
    let image = png(48, 1, 21);
    let (st, _, j) = submit(
        &spec,
        &s,
        form(Some(image.clone()), Some(&json!({"iterations": 2}))),
        &[("prefer", "wait=30")],
    )
    .await;
    assert_eq!(st, 200, "{j}");
    let id = j["id"].as_str().unwrap();
    let path = format!("/v1/jobs/{id}/input");
    let (st, h, _) = call(
        &spec,
        client().get(s.url(&path)),
        "GET",
        "/v1/jobs/{id}/input",
    )
    .await;
    assert_eq!(
        (st, h["content-type"].to_str().unwrap()),
        (200, "image/png")
    );
    let bytes = client()
        .get(s.url(&path))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    assert_eq!(&bytes[..], &image[..], "the bytes as uploaded");
    // No such job: 404 with its problem code.
    let missing = "/v1/jobs/01890000-0000-7000-8000-000000000000/input";
    let (st, _, p) = call(
        &spec,
        client().get(s.url(missing)),
        "GET",
        "/v1/jobs/{id}/input",
    )
    .await;
    assert_eq!(
        (st, p.unwrap()["code"].as_str().unwrap()),
        (404, "job_not_found")
    );
    s.stop().await;
}
