//! What the service refuses: each limit answers with its status and problem code, and bad
//! input gets its problem code while the server keeps serving.

use super::submit;
use crate::support::service::*;
use serde_json::{json, Value};
use std::time::Duration;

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
async fn oversized_headers_and_announced_bodies_are_refused_before_reading() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let s = TestServer::start(|_| {}).await;
    let c = client();
    // Headers over 16 KiB in all: 431 with its problem code.
    let r = c
        .get(s.url("/healthz"))
        .header("x-padding", "a".repeat(20_000))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 431);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["code"], "headers_too_large");
    // Under the limit: served.
    let r = c
        .get(s.url("/healthz"))
        .header("x-padding", "a".repeat(8_000))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    // A 1 GiB body announced by Content-Length: 413 at once, with nothing of it sent.
    let addr = s.base.trim_start_matches("http://").to_string();
    let mut sock = tokio::net::TcpStream::connect(&addr).await.unwrap();
    sock.write_all(
        b"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary=b\r\n\
          Content-Length: 1073741824\r\n\r\n",
    )
    .await
    .unwrap();
    let mut buf = vec![0u8; 512];
    let n = tokio::time::timeout(Duration::from_secs(10), sock.read(&mut buf))
        .await
        .expect("an answer before any body byte")
        .unwrap();
    let head = String::from_utf8_lossy(&buf[..n]).to_string();
    assert!(head.starts_with("HTTP/1.1 413"), "{head}");
    assert!(head.contains("payload_too_large"), "{head}");
    let r = c.get(s.url("/healthz")).send().await.unwrap();
    assert_eq!(r.status(), 200, "the server keeps serving");
    s.stop().await;
}
