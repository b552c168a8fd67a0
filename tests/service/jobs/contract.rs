//! The server's outside: health, readiness, metrics and the served spec; every route and
//! problem code in openapi.yaml; `linesplat serve` refusing an unusable blob URL at start-up.

use super::submit;
use crate::support::service::*;
use linesplat::service::http::routes;
use linesplat::service::problem::Code;
use serde_json::json;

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
