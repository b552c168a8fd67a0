//! Secrets stay out of logs and answers: a full run of `linesplat serve` (as a child process,
//! at `RUST_LOG=debug`) with an API key, a wrong token, a webhook secret and a webhook whose URL
//! carries a query secret and whose deliveries fail, and then a grep of its log and of every
//! answer for each secret.

use crate::support::service::*;
use serde_json::json;
use std::time::{Duration, Instant};

const WEBHOOK_SECRET: &str = "whsec_c2VjcmV0LXNpZ25pbmcta2V5LW9mLTMyLWJ5dGVzISE=";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_and_webhook_secrets_never_reach_logs_or_problems() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let keys = std::process::Command::new(env!("CARGO_BIN_EXE_linesplat"))
        .args(["keys", "add", "secrets-test", "--data-dir"])
        .arg(&data)
        .output()
        .expect("linesplat keys add");
    assert!(keys.status.success(), "{keys:?}");
    let out = String::from_utf8_lossy(&keys.stdout);
    let token = out
        .split_whitespace()
        .find(|w| w.starts_with("ls_"))
        .unwrap_or_else(|| panic!("no token in {out}"))
        .to_string();
    // The secret part of the token (ls_ID_SECRET): the id may be logged, the secret never.
    let token_secret = token.rsplit('_').next().unwrap().to_string();
    assert!(token_secret.len() >= 16, "{token}");
    // A port with nothing listening: every delivery fails and its error is recorded.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let log = dir.path().join("serve.log");
    let srv = spawn_serve(
        [
            "--data-dir".to_string(),
            data.display().to_string(),
            "--webhook-allow-hosts".into(),
            format!("127.0.0.1:{port}"),
            "--webhook-attempts".into(),
            "2".into(),
            "--webhook-backoff-seconds".into(),
            "1".into(),
        ],
        &[
            ("RUST_LOG", "debug".to_string()),
            ("LINESPLAT_WEBHOOK_SECRET", WEBHOOK_SECRET.to_string()),
        ],
        &log,
    );
    let c = client();
    let url = |p: &str| format!("{}{p}", srv.base);
    let mut answers = String::new();
    // A wrong token (of the right shape) and a malformed one.
    for bad in [
        format!(
            "{}_wrongsecretwrongsecret",
            token.rsplit_once('_').unwrap().0
        ),
        "not-a-token-at-all-secretish".to_string(),
    ] {
        let r = c
            .get(url("/v1/jobs"))
            .bearer_auth(&bad)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 401);
        let body = r.text().await.unwrap();
        assert!(!body.contains(&bad), "{body}");
        answers.push_str(&body);
    }
    // A job with the valid token, whose webhook URL carries a query secret.
    let hook = format!("http://127.0.0.1:{port}/hook?key=querysecret0123456789");
    let r = c
        .post(url("/v1/jobs"))
        .bearer_auth(&token)
        .multipart(form(
            Some(png(48, 1, 3)),
            Some(&json!({"iterations": 3, "webhook_url": hook})),
        ))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let job: serde_json::Value = r.json().await.unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    // Until both deliveries have failed.
    let t0 = Instant::now();
    loop {
        let j: serde_json::Value = c
            .get(url(&format!("/v1/jobs/{id}")))
            .bearer_auth(&token)
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if j["webhook"]["status"] == "failed" {
            answers.push_str(&j.to_string());
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "{j}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    drop(srv);
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.contains(&id), "the log covers the job:\n{text}");
    for (what, secret) in [
        ("the token's secret", token_secret.as_str()),
        ("the wrong token", "wrongsecretwrongsecret"),
        ("the malformed token", "not-a-token-at-all-secretish"),
        (
            "the webhook secret",
            WEBHOOK_SECRET.trim_start_matches("whsec_"),
        ),
        ("the webhook URL's query", "querysecret0123456789"),
    ] {
        assert!(!text.contains(secret), "{what} is in the log:\n{text}");
        if what != "the webhook URL's query" {
            assert!(
                !answers.contains(secret),
                "{what} is in an answer: {answers}"
            );
        }
    }
}
