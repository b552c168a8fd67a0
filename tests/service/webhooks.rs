//! Webhooks against a real server (SQLite, or PostgreSQL with `LINESPLAT_TEST_DATABASE_URL`)
//! and a receiver this test starts on 127.0.0.1: the signature is checked with an HMAC-SHA256
//! computed here by hand (RFC 2104 over `sha2`, not the crate's code), the Standard Webhooks
//! headers and the body (the job resource, held to openapi.yaml); failed tries (a receiver that
//! hangs past the timeout, then answers 500) are retried with backoff under one `webhook-id`
//! while the workers go on; used-up tries end `failed`; a pending delivery survives a restart;
//! URLs off the allow-list, and every URL on a server without one, are refused at submission
//! with a 422 problem and nothing stored.

use crate::support::service::*;
use axum::http::{HeaderMap, StatusCode, Uri};
use base64::Engine;
use linesplat::service::webhooks::{AllowList, Secret, WebhookConfig};
use serde_json::{json, Value};
use sha2::{Digest, Sha256};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(90);
const SECRET: &str = "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw";

/// HMAC-SHA256 (RFC 2104), written out here so the test does not trust the crate's signer.
fn hmac_sha256(key: &[u8], msg: &[u8]) -> [u8; 32] {
    let mut k = [0u8; 64];
    if key.len() > 64 {
        k[..32].copy_from_slice(&Sha256::digest(key));
    } else {
        k[..key.len()].copy_from_slice(key);
    }
    let mut inner = Sha256::new();
    inner.update(k.map(|b| b ^ 0x36));
    inner.update(msg);
    let mut outer = Sha256::new();
    outer.update(k.map(|b| b ^ 0x5c));
    outer.update(inner.finalize());
    let mut tag = [0u8; 32];
    tag.copy_from_slice(&outer.finalize());
    tag
}

/// Whether `header` (space-separated `v1,<base64>` signatures) holds the signature of
/// `id.timestamp.body` under `secret` (`whsec_<base64>`).
fn verify(secret: &str, id: &str, timestamp: &str, body: &[u8], header: &str) -> bool {
    let b64 = base64::engine::general_purpose::STANDARD;
    let key = b64
        .decode(secret.strip_prefix("whsec_").expect("whsec_ prefix"))
        .expect("secret base64");
    let mut msg = format!("{id}.{timestamp}.").into_bytes();
    msg.extend_from_slice(body);
    let want = b64.encode(hmac_sha256(&key, &msg));
    header
        .split(' ')
        .filter_map(|s| s.strip_prefix("v1,"))
        .any(|s| s == want)
}

/// One request the receiver got.
#[derive(Clone, Debug)]
struct Got {
    path: String,
    headers: HeaderMap,
    body: Vec<u8>,
    at: Instant,
}

impl Got {
    fn header(&self, name: &str) -> String {
        self.headers
            .get(name)
            .and_then(|v| v.to_str().ok())
            .unwrap_or_else(|| panic!("no {name} header: {:?}", self.headers))
            .to_string()
    }

    fn json(&self) -> Value {
        serde_json::from_slice(&self.body).expect("webhook body is JSON")
    }
}

/// What the receiver does with the n-th request (beyond the plan: 204).
#[derive(Clone, Copy, Debug)]
enum Answer {
    Status(u16),
    /// Holds the request this long, then answers 204.
    Hang(Duration),
}

#[derive(Clone)]
struct Receiver {
    port: u16,
    got: Arc<Mutex<Vec<Got>>>,
    /// Requests answered so far (a hanging one counts once it is answered).
    answered: Arc<Mutex<usize>>,
}

impl Receiver {
    /// A receiver on 127.0.0.1 (any free port) following `plan`.
    async fn start(plan: Vec<Answer>) -> Receiver {
        let got: Arc<Mutex<Vec<Got>>> = Arc::default();
        let answered: Arc<Mutex<usize>> = Arc::default();
        let (g, a) = (got.clone(), answered.clone());
        let app = axum::Router::new().fallback(
            move |uri: Uri, headers: HeaderMap, body: axum::body::Bytes| {
                let (g, a, plan) = (g.clone(), a.clone(), plan.clone());
                async move {
                    let n = {
                        let mut v = g.lock().unwrap();
                        v.push(Got {
                            path: uri.to_string(),
                            headers,
                            body: body.to_vec(),
                            at: Instant::now(),
                        });
                        v.len() - 1
                    };
                    let code = match plan.get(n).copied() {
                        Some(Answer::Status(s)) => s,
                        Some(Answer::Hang(d)) => {
                            tokio::time::sleep(d).await;
                            204
                        }
                        None => 204,
                    };
                    *a.lock().unwrap() += 1;
                    StatusCode::from_u16(code).unwrap()
                }
            },
        );
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind receiver");
        let port = listener.local_addr().unwrap().port();
        tokio::spawn(async move {
            let _ = axum::serve(listener, app).await;
        });
        Receiver {
            port,
            got,
            answered,
        }
    }

    fn url(&self, path: &str) -> String {
        format!("http://127.0.0.1:{}{path}", self.port)
    }

    fn got(&self) -> Vec<Got> {
        self.got.lock().unwrap().clone()
    }

    async fn wait_for(&self, n: usize) -> Vec<Got> {
        let t = Instant::now();
        loop {
            let g = self.got();
            if g.len() >= n {
                return g;
            }
            assert!(
                t.elapsed() < T,
                "the receiver got {} of {n} requests",
                g.len()
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

fn hooks(allow: &[String], attempts: u32, backoff_ms: u64, timeout_ms: u64) -> WebhookConfig {
    WebhookConfig {
        allow: AllowList::parse(allow).expect("allow-list"),
        secret: Some(Secret::parse(SECRET).expect("secret")),
        attempts,
        backoff: Duration::from_millis(backoff_ms),
        timeout: Duration::from_millis(timeout_ms),
    }
}

async fn submit(s: &TestServer, opts: &Value) -> (u16, Value) {
    let req = client()
        .post(s.url("/v1/jobs"))
        .multipart(form(Some(png(96, 3, 7)), Some(opts)));
    let (st, _, j) = call(spec(), req, "POST", "/v1/jobs").await;
    (st, j.unwrap_or(Value::Null))
}

async fn jobs(s: &TestServer) -> Vec<Value> {
    let (st, _, j) = call(spec(), client().get(s.url("/v1/jobs")), "GET", "/v1/jobs").await;
    assert_eq!(st, 200);
    j.expect("json")["jobs"]
        .as_array()
        .cloned()
        .unwrap_or_default()
}

/// Checks the Standard Webhooks headers and the signature of a received try of job `id`.
fn check_signed(g: &Got, id: &str, status: &str) -> Value {
    assert_eq!(g.header("content-type"), "application/json");
    assert_eq!(g.header("webhook-id"), format!("job_{id}_{status}"));
    let ts = g.header("webhook-timestamp");
    let secs: i64 = ts.parse().expect("webhook-timestamp is Unix seconds");
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs() as i64;
    assert!((now - secs).abs() < 120, "timestamp {secs} vs now {now}");
    let sig = g.header("webhook-signature");
    assert!(
        verify(SECRET, &g.header("webhook-id"), &ts, &g.body, &sig),
        "signature {sig} does not verify"
    );
    // The check can fail: another body, timestamp or secret does not verify.
    let mut tampered = g.body.clone();
    tampered.push(b' ');
    assert!(!verify(
        SECRET,
        &g.header("webhook-id"),
        &ts,
        &tampered,
        &sig
    ));
    assert!(!verify(
        SECRET,
        &g.header("webhook-id"),
        &(secs + 1).to_string(),
        &g.body,
        &sig
    ));
    assert!(!verify(
        "whsec_AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA",
        &g.header("webhook-id"),
        &ts,
        &g.body,
        &sig
    ));
    let v = g.json();
    spec().validate(&spec().schema("Job"), &v, "webhook body");
    assert_eq!(v["id"], id);
    assert_eq!(v["status"], status);
    v
}

#[tokio::test]
async fn a_finished_job_is_posted_signed_to_the_receiver() {
    let r = Receiver::start(vec![]).await;
    let allow = vec![format!("127.0.0.1:{}", r.port)];
    let s = TestServer::start(|c| c.webhooks = hooks(&allow, 3, 100, 5000)).await;
    let url = r.url("/hooks/linesplat?token=abc");
    let (st, job) = submit(&s, &json!({"iterations": 0, "webhook_url": url})).await;
    assert_eq!(st, 202, "{job}");
    let id = job["id"].as_str().expect("id").to_string();
    assert_eq!(job["webhook"]["url"], url);
    if !terminal(&job) {
        assert_eq!(job["webhook"]["status"], "waiting", "{job}");
        assert_eq!(job["webhook"]["attempts"], 0);
    }

    let got = r.wait_for(1).await;
    let g = &got[0];
    assert_eq!(g.path, "/hooks/linesplat?token=abc");
    let body = check_signed(g, &id, "succeeded");
    assert_eq!(body["webhook"]["url"], url);
    assert_eq!(body["webhook"]["attempts"], 1);
    assert!(body["links"]["results"]["svg"].is_string(), "{body}");

    let c = client();
    let v = wait_job(&c, &s, &id, T, |v| v["webhook"]["status"] == "delivered").await;
    assert_eq!(v["status"], "succeeded");
    assert_eq!(v["webhook"]["attempts"], 1);
    assert!(v["webhook"]["delivered_at"].is_string(), "{v}");
    assert!(v["webhook"]["last_error"].is_null() && v["webhook"]["next_attempt_at"].is_null());
    // Exactly one delivery: nothing more comes.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(r.got().len(), 1);
    let m = c
        .get(s.url("/metrics"))
        .send()
        .await
        .expect("metrics")
        .text()
        .await
        .expect("metrics text");
    assert!(m.contains("linesplat_webhooks_delivered_total 1\n"), "{m}");

    // A job without a webhook says so and sends nothing.
    let (st, plain) = submit(&s, &json!({"iterations": 0})).await;
    assert_eq!(st, 202);
    assert!(plain["webhook"].is_null(), "{plain}");
    let pid = plain["id"].as_str().unwrap().to_string();
    wait_job(&c, &s, &pid, T, terminal).await;
    tokio::time::sleep(Duration::from_millis(1200)).await;
    assert_eq!(r.got().len(), 1);
    s.stop().await;
}

#[tokio::test]
async fn failed_tries_are_retried_with_backoff_under_one_id_and_never_hold_up_jobs() {
    // Try 1 hangs past the 3 s timeout, try 2 gets 500, try 3 is delivered.
    let r = Receiver::start(vec![
        Answer::Hang(Duration::from_secs(20)),
        Answer::Status(500),
    ])
    .await;
    let allow = vec![format!("127.0.0.1:{}", r.port)];
    let s = TestServer::start(|c| c.webhooks = hooks(&allow, 5, 800, 3000)).await;
    let (st, job) = submit(&s, &json!({"iterations": 0, "webhook_url": r.url("/h")})).await;
    assert_eq!(st, 202, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    r.wait_for(1).await;

    // While the receiver holds the first try, the (only) worker runs the next job to its end.
    let (st, other) = submit(&s, &json!({"iterations": 0})).await;
    assert_eq!(st, 202);
    let oid = other["id"].as_str().unwrap().to_string();
    let c = client();
    wait_job(&c, &s, &oid, T, terminal).await;
    assert_eq!(r.got().len(), 1, "the first try is still in flight");
    assert_eq!(*r.answered.lock().unwrap(), 0, "and not answered");

    // After the 500 the delivery waits, pending, with the error shown.
    let v = wait_job(&c, &s, &id, T, |v| {
        v["webhook"]["last_error"]
            .as_str()
            .is_some_and(|e| e.contains("500"))
    })
    .await;
    assert_eq!(v["webhook"]["status"], "pending", "{v}");
    assert_eq!(v["webhook"]["attempts"], 2);
    assert!(v["webhook"]["next_attempt_at"].is_string(), "{v}");

    let v = wait_job(&c, &s, &id, T, |v| v["webhook"]["status"] == "delivered").await;
    assert_eq!(v["webhook"]["attempts"], 3);
    let got = r.got();
    assert_eq!(got.len(), 3, "{got:?}");
    for (n, g) in got.iter().enumerate() {
        let body = check_signed(g, &id, "succeeded");
        assert_eq!(body["webhook"]["attempts"], n as i64 + 1);
    }
    // Backoff: the timeout (3 s) then 0.8 s before try 2; 1.6 s after the 500 before try 3.
    let gap1 = got[1].at - got[0].at;
    let gap2 = got[2].at - got[1].at;
    assert!(gap1 >= Duration::from_millis(3700), "try 2 after {gap1:?}");
    assert!(gap2 >= Duration::from_millis(1500), "try 3 after {gap2:?}");
    s.stop().await;
}

#[tokio::test]
async fn used_up_tries_end_failed_with_the_last_error() {
    let r = Receiver::start(vec![Answer::Status(503); 10]).await;
    let allow = vec![format!("127.0.0.1:{}", r.port)];
    let s = TestServer::start(|c| c.webhooks = hooks(&allow, 2, 100, 2000)).await;
    let (st, job) = submit(&s, &json!({"iterations": 0, "webhook_url": r.url("/h")})).await;
    assert_eq!(st, 202, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let c = client();
    let v = wait_job(&c, &s, &id, T, |v| v["webhook"]["status"] == "failed").await;
    assert_eq!(v["webhook"]["attempts"], 2);
    assert!(
        v["webhook"]["last_error"]
            .as_str()
            .is_some_and(|e| e.contains("503")),
        "{v}"
    );
    assert!(v["webhook"]["delivered_at"].is_null());
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(r.got().len(), 2, "no try past the configured 2");
    s.stop().await;
}

#[tokio::test]
async fn a_pending_delivery_survives_a_restart() {
    // The first try fails; the retry is 3 s away; the server stops before it and a new
    // server over the same database makes it.
    let r = Receiver::start(vec![Answer::Status(500)]).await;
    let allow = vec![format!("127.0.0.1:{}", r.port)];
    let cfg = hooks(&allow, 5, 3000, 2000);
    let s = TestServer::start({
        let cfg = cfg.clone();
        |c| c.webhooks = cfg
    })
    .await;
    let (st, job) = submit(&s, &json!({"iterations": 0, "webhook_url": r.url("/h")})).await;
    assert_eq!(st, 202, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let c = client();
    wait_job(&c, &s, &id, T, |v| {
        v["webhook"]["attempts"] == 1 && v["webhook"]["last_error"].is_string()
    })
    .await;
    let dir = s.stop().await;
    assert_eq!(r.got().len(), 1);

    let s = TestServer::start_in(dir, |c| c.webhooks = cfg).await;
    let v = wait_job(&c, &s, &id, T, |v| v["webhook"]["status"] == "delivered").await;
    assert_eq!(v["webhook"]["attempts"], 2);
    let got = r.got();
    assert_eq!(got.len(), 2);
    check_signed(&got[1], &id, "succeeded");
    assert_eq!(got[0].header("webhook-id"), got[1].header("webhook-id"));
    s.stop().await;
}

#[tokio::test]
async fn canceled_and_failed_jobs_are_posted_too() {
    let r = Receiver::start(vec![]).await;
    let allow = vec![format!("127.0.0.1:{}", r.port)];
    let s = TestServer::start(|c| c.webhooks = hooks(&allow, 3, 100, 5000)).await;
    let c = client();
    // Canceled while queued: the one worker is busy with a long fit.
    let req = c.post(s.url("/v1/jobs")).multipart(form(
        Some(png(384, 12, 3)),
        Some(&json!({"iterations": 2000, "time_limit": 60})),
    ));
    let (st, _, blocker) = call(spec(), req, "POST", "/v1/jobs").await;
    assert_eq!(st, 202);
    let blocker = blocker.unwrap()["id"].as_str().unwrap().to_string();
    let (st, job) = submit(&s, &json!({"iterations": 0, "webhook_url": r.url("/c")})).await;
    assert_eq!(st, 202);
    let id = job["id"].as_str().unwrap().to_string();
    // The queued job is canceled at once (200); the blocker is running (202) or, had the
    // worker not taken it yet, queued too (200).
    for (j, want) in [(&id, &[200][..]), (&blocker, &[200, 202][..])] {
        let resp = c
            .post(s.url(&format!("/v1/jobs/{j}/cancel")))
            .send()
            .await
            .expect("cancel");
        assert!(
            want.contains(&resp.status().as_u16()),
            "cancel {j}: {}",
            resp.status()
        );
    }
    let got = r.wait_for(1).await;
    check_signed(&got[0], &id, "canceled");
    wait_job(&c, &s, &id, T, |v| v["webhook"]["status"] == "delivered").await;

    // Failed: a job whose input is missing (inserted behind the API's back).
    use linesplat::service::store::NewJob;
    let fid = "0190a000-0000-7000-8000-0000000000f1".to_string();
    s.shared
        .store
        .insert(&NewJob {
            id: fid.clone(),
            options: job["options"].to_string(),
            input_format: "png".into(),
            input_bytes: 1,
            width: 1,
            height: 1,
            has_init: false,
            max_attempts: 1,
            idempotency_key: None,
            request_hash: "h".into(),
            owner: None,
            webhook_url: Some(r.url("/f")),
            clip: None,
        })
        .await
        .expect("insert");
    s.shared.wake.notify_one();
    let got = r.wait_for(2).await;
    let body = check_signed(&got[1], &fid, "failed");
    assert_eq!(body["error"]["code"], "input_missing", "{body}");
    assert_eq!(got[1].path, "/f");
    s.stop().await;
}

/// A node without webhook settings delivers nothing and leaves the delivery pending; a node
/// that claims the last try and dies uses it up: the next node records the delivery failed
/// without sending it again.
#[tokio::test]
async fn a_last_try_cut_off_with_its_node_ends_failed() {
    use linesplat::service::store::NewJob;
    let r = Receiver::start(vec![]).await;
    let s = TestServer::start(|_| {}).await;
    let id = "0190a000-0000-7000-8000-0000000000c1".to_string();
    // A failing job (no input blob) that names a webhook, inserted behind the API's back.
    let (_, probe) = submit(&s, &json!({"iterations": 0})).await;
    s.shared
        .store
        .insert(&NewJob {
            id: id.clone(),
            options: probe["options"].to_string(),
            input_format: "png".into(),
            input_bytes: 1,
            width: 1,
            height: 1,
            has_init: false,
            max_attempts: 1,
            idempotency_key: None,
            request_hash: "h".into(),
            owner: None,
            webhook_url: Some(r.url("/x")),
            clip: None,
        })
        .await
        .expect("insert");
    s.shared.wake.notify_one();
    let c = client();
    let v = wait_job(&c, &s, &id, T, terminal).await;
    assert_eq!(v["status"], "failed");
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let v = wait_job(&c, &s, &id, T, |_| true).await;
    assert_eq!(v["webhook"]["status"], "pending", "{v}");
    assert_eq!(
        v["webhook"]["attempts"], 0,
        "this node has no webhook settings"
    );
    // A node claims the one try and dies before sending it.
    let claimed = s
        .shared
        .store
        .claim_webhook(Duration::from_millis(300))
        .await
        .expect("claim")
        .expect("due");
    assert_eq!(claimed.id, id);
    let dir = s.stop().await;
    let allow = vec![format!("127.0.0.1:{}", r.port)];
    let s = TestServer::start_in(dir, |c| c.webhooks = hooks(&allow, 1, 100, 2000)).await;
    let v = wait_job(&c, &s, &id, T, |v| v["webhook"]["status"] == "failed").await;
    assert_eq!(v["webhook"]["attempts"], 2);
    assert!(
        v["webhook"]["last_error"]
            .as_str()
            .is_some_and(|e| e.contains("cut off")),
        "{v}"
    );
    assert!(r.got().is_empty(), "nothing sent past the last try");
    s.stop().await;
}

/// The store's side on its own: a lease that runs out fails the job and queues its webhook;
/// claims take one try each and are leases; outcomes are fenced by the attempt number.
#[tokio::test]
async fn the_store_queues_claims_and_fences_deliveries() {
    use linesplat::service::store::{NewJob, Store, WebhookOutcome};
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&db_url(dir.path()).await, Duration::from_secs(60))
        .await
        .unwrap();
    let new = |id: &str, hook: Option<&str>| NewJob {
        id: id.into(),
        options: "{}".into(),
        input_format: "png".into(),
        input_bytes: 1,
        width: 1,
        height: 1,
        has_init: false,
        max_attempts: 1,
        idempotency_key: None,
        request_hash: "h".into(),
        owner: None,
        webhook_url: hook.map(str::to_string),
        clip: None,
    };
    let (a, b) = (
        "0190a000-0000-7000-8000-0000000000a1",
        "0190a000-0000-7000-8000-0000000000a2",
    );
    store
        .insert(&new(a, Some("http://h.example/x")))
        .await
        .unwrap();
    store.insert(&new(b, None)).await.unwrap();
    assert!(store
        .claim_webhook(Duration::from_secs(5))
        .await
        .unwrap()
        .is_none());
    // Both run; their worker dies; the reaper fails them (one attempt each).
    let lease = Duration::from_millis(30);
    store.claim("w", lease).await.unwrap().unwrap();
    store.claim("w", lease).await.unwrap().unwrap();
    tokio::time::sleep(Duration::from_millis(80)).await;
    assert!(!store.expire_leases().await.unwrap().is_empty());
    let row = store
        .claim_webhook(Duration::from_millis(200))
        .await
        .unwrap()
        .expect("a's delivery is due");
    assert_eq!((row.id.as_str(), row.status.as_str()), (a, "failed"));
    assert_eq!(row.webhook_attempts, 1);
    assert_eq!(row.webhook_status.as_deref(), Some("pending"));
    // b has no webhook; a is claimed: nothing else is due.
    assert!(store
        .claim_webhook(Duration::from_secs(5))
        .await
        .unwrap()
        .is_none());
    assert!(store
        .job(b)
        .await
        .unwrap()
        .unwrap()
        .webhook_status
        .is_none());
    // The claim lapses: the try is taken up again (attempt 2); attempt 1's outcome is fenced.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let again = store
        .claim_webhook(Duration::from_secs(5))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(again.webhook_attempts, 2);
    let late = WebhookOutcome::Delivered;
    assert!(!store.webhook_outcome(a, 1, &late).await.unwrap(), "fenced");
    let retry = WebhookOutcome::Retry {
        after: Duration::from_secs(60),
        error: "HTTP 500".into(),
    };
    assert!(store.webhook_outcome(a, 2, &retry).await.unwrap());
    assert!(
        store
            .claim_webhook(Duration::from_secs(5))
            .await
            .unwrap()
            .is_none(),
        "not due"
    );
    let j = store.job(a).await.unwrap().unwrap();
    assert_eq!(j.webhook_status.as_deref(), Some("pending"));
    assert_eq!(j.webhook_last_error.as_deref(), Some("HTTP 500"));
    let failed = WebhookOutcome::Failed {
        error: "no try left".into(),
    };
    assert!(store.webhook_outcome(a, 2, &failed).await.unwrap());
    assert!(!store.webhook_outcome(a, 2, &late).await.unwrap(), "final");
    let j = store.job(a).await.unwrap().unwrap();
    assert_eq!(j.webhook_status.as_deref(), Some("failed"));
    store.close().await;
}

#[tokio::test]
async fn urls_off_the_allow_list_are_refused_at_submission() {
    let r = Receiver::start(vec![]).await;
    let allow = vec![format!("127.0.0.1:{}", r.port), "*.example.com".to_string()];
    let s = TestServer::start(|c| c.webhooks = hooks(&allow, 3, 100, 2000)).await;
    let other_port = if r.port == 65535 { 1 } else { r.port + 1 };
    for (url, code) in [
        (
            format!("http://127.0.0.1:{other_port}/h"),
            "webhook_host_not_allowed",
        ),
        (
            format!("http://localhost:{}/h", r.port),
            "webhook_host_not_allowed",
        ),
        (
            "http://169.254.169.254/latest/meta-data/".to_string(),
            "webhook_host_not_allowed",
        ),
        (
            "http://example.com/h".to_string(),
            "webhook_host_not_allowed",
        ),
        ("http://[::1]/h".to_string(), "webhook_host_not_allowed"),
        // https is refused unless built with the webhooks-https feature; then its host rules.
        (
            format!("https://127.0.0.1:{other_port}/h"),
            if linesplat::service::webhooks::HTTPS {
                "webhook_host_not_allowed"
            } else {
                "invalid_webhook_url"
            },
        ),
        ("file:///etc/passwd".to_string(), "invalid_webhook_url"),
        (
            format!("http://user:pw@127.0.0.1:{}/h", r.port),
            "invalid_webhook_url",
        ),
        ("not a url".to_string(), "invalid_webhook_url"),
    ] {
        let (st, p) = submit(&s, &json!({"iterations": 0, "webhook_url": url})).await;
        assert_eq!(st, 422, "{url}: {p}");
        assert_eq!(p["code"], code, "{url}: {p}");
        assert!(p["detail"].as_str().unwrap().contains("webhook_url"), "{p}");
    }
    assert!(jobs(&s).await.is_empty(), "nothing stored");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(r.got().is_empty());
    s.stop().await;
}

#[tokio::test]
async fn without_an_allow_list_webhooks_are_refused() {
    let s = TestServer::start(|_| {}).await;
    assert!(!s.shared.config.webhooks.enabled());
    let (st, p) = submit(
        &s,
        &json!({"iterations": 0, "webhook_url": "http://127.0.0.1:9/h"}),
    )
    .await;
    assert_eq!(st, 422, "{p}");
    assert_eq!(p["code"], "webhooks_disabled");
    assert!(jobs(&s).await.is_empty(), "nothing stored");
    s.stop().await;
}
