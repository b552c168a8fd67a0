//! API keys against a real server (SQLite, or PostgreSQL with `LINESPLAT_TEST_DATABASE_URL`):
//! authentication off without keys and on with them (401 otherwise), tenant isolation on
//! every job endpoint (another key's job is 404, never 403; listings show only one's own
//! jobs; Idempotency-Keys and resumes are per key), and per-key rate limits and quotas (429
//! with Retry-After). Every response is checked against openapi.yaml.

use crate::support::service::*;
use linesplat::service::auth::new_key;
use serde_json::{json, Value};
use std::time::Duration;

const T: Duration = Duration::from_secs(90);

/// Adds a key to the server's database; returns its token. Waits out the cached auth mode.
async fn add_key(s: &TestServer, name: &str, rate: Option<i64>, max_active: Option<i64>) -> String {
    let (row, token) = new_key(name, rate, max_active);
    s.shared.store.add_key(&row).await.expect("add key");
    tokio::time::sleep(linesplat::service::auth::MODE_TTL + Duration::from_millis(100)).await;
    token
}

fn bearer(req: reqwest::RequestBuilder, token: Option<&str>) -> reqwest::RequestBuilder {
    match token {
        Some(t) => req.header("authorization", format!("Bearer {t}")),
        None => req,
    }
}

async fn submit_as(
    s: &TestServer,
    token: Option<&str>,
    opts: &Value,
    headers: &[(&str, &str)],
) -> (u16, reqwest::header::HeaderMap, Value) {
    let mut req = bearer(client().post(s.url("/v1/jobs")), token)
        .multipart(form(Some(png(96, 3, 7)), Some(opts)));
    for (k, v) in headers {
        req = req.header(*k, *v);
    }
    let (st, h, j) = call(spec(), req, "POST", "/v1/jobs").await;
    (st, h, j.unwrap_or(Value::Null))
}

async fn get_as(s: &TestServer, token: Option<&str>, path: &str, tmpl: &str) -> (u16, Value) {
    let (st, _, j) = call(
        spec(),
        bearer(client().get(s.url(path)), token),
        "GET",
        tmpl,
    )
    .await;
    (st, j.unwrap_or(Value::Null))
}

async fn wait_done(s: &TestServer, token: &str, id: &str) -> Value {
    let t = std::time::Instant::now();
    loop {
        let (st, v) = get_as(s, Some(token), &format!("/v1/jobs/{id}"), "/v1/jobs/{id}").await;
        assert_eq!(st, 200);
        if terminal(&v) {
            return v;
        }
        assert!(t.elapsed() < T, "job {id} did not finish: {v}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test]
async fn without_keys_auth_is_off_and_with_keys_every_v1_request_needs_one() {
    let s = TestServer::start(|_| {}).await;
    let opts = json!({"iterations": 0});
    let (st, _, open_job) = submit_as(&s, None, &opts, &[]).await;
    assert_eq!(st, 202, "no keys: no authentication");
    let open_id = open_job["id"].as_str().unwrap().to_string();

    let a = add_key(&s, "a", None, None).await;
    let (st, h, p) = submit_as(&s, None, &opts, &[]).await;
    assert_eq!((st, p["code"].as_str()), (401, Some("unauthorized")));
    assert!(h["www-authenticate"]
        .to_str()
        .unwrap()
        .starts_with("Bearer"));
    for (path, tmpl) in [
        ("/v1/jobs".to_string(), "/v1/jobs"),
        (format!("/v1/jobs/{open_id}"), "/v1/jobs/{id}"),
        (format!("/v1/jobs/{open_id}/result"), "/v1/jobs/{id}/result"),
        (format!("/v1/jobs/{open_id}/events"), "/v1/jobs/{id}/events"),
    ] {
        let (st, _) = get_as(&s, None, &path, tmpl).await;
        assert_eq!(st, 401, "{path} without a key");
        let (st, _) = get_as(&s, Some("ls_nope_nope"), &path, tmpl).await;
        assert_eq!(st, 401, "{path} with an unknown key");
    }
    let (st, _, _) = call(
        spec(),
        client().post(s.url(&format!("/v1/jobs/{open_id}/cancel"))),
        "POST",
        "/v1/jobs/{id}/cancel",
    )
    .await;
    assert_eq!(st, 401);
    let r = client()
        .post(s.url("/v1/jobs"))
        .header("authorization", "Basic YTpi")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401, "only Bearer");
    // Operations stay open.
    assert_eq!(
        client()
            .get(s.url("/healthz"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    assert_eq!(
        client()
            .get(s.url("/openapi.yaml"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    // With a key: works; the job made while auth was off belongs to nobody.
    let (st, _, j) = submit_as(&s, Some(&a), &opts, &[]).await;
    assert_eq!(st, 202, "{j}");
    let (st, _) = get_as(
        &s,
        Some(&a),
        &format!("/v1/jobs/{open_id}"),
        "/v1/jobs/{id}",
    )
    .await;
    assert_eq!(st, 404);
    // A revoked key is refused at once.
    let id = a.split('_').nth(1).unwrap();
    assert!(s.shared.store.revoke_key(id).await.unwrap());
    let (st, _) = get_as(&s, Some(&a), "/v1/jobs", "/v1/jobs").await;
    assert_eq!(st, 401);
    s.stop().await;
}

#[tokio::test]
async fn one_key_never_reads_lists_streams_cancels_deletes_or_resumes_another_keys_jobs() {
    let s = TestServer::start(|_| {}).await;
    let a = add_key(&s, "a", None, None).await;
    let b = add_key(&s, "b", None, None).await;
    let opts = json!({"iterations": 15, "seed": 3});
    let (st, _, ja) = submit_as(&s, Some(&a), &opts, &[("idempotency-key", "same-key")]).await;
    assert_eq!(st, 202);
    let ida = ja["id"].as_str().unwrap().to_string();
    // The same Idempotency-Key from B is B's own, new job.
    let (st, h, jb) = submit_as(&s, Some(&b), &opts, &[("idempotency-key", "same-key")]).await;
    assert_eq!(st, 202, "{jb}");
    assert!(h.get("idempotent-replayed").is_none());
    let idb = jb["id"].as_str().unwrap().to_string();
    assert_ne!(ida, idb);
    assert_eq!(wait_done(&s, &a, &ida).await["status"], "succeeded");
    assert_eq!(wait_done(&s, &b, &idb).await["status"], "succeeded");

    // B reads nothing of A's job: 404 with the same body as a missing job.
    let missing = "0190a000-0000-7000-8000-0000000000ff";
    for (path, tmpl) in [
        ("/v1/jobs/{}", "/v1/jobs/{id}"),
        ("/v1/jobs/{}/result", "/v1/jobs/{id}/result"),
        ("/v1/jobs/{}/events", "/v1/jobs/{id}/events"),
    ] {
        let (st, p) = get_as(&s, Some(&b), &path.replace("{}", &ida), tmpl).await;
        assert_eq!(
            (st, p["code"].as_str()),
            (404, Some("job_not_found")),
            "{path}"
        );
        let (_, q) = get_as(&s, Some(&b), &path.replace("{}", missing), tmpl).await;
        assert_eq!(
            p["detail"].as_str().unwrap().replace(&ida, "ID"),
            q["detail"].as_str().unwrap().replace(missing, "ID"),
            "indistinguishable from a missing job"
        );
        let (st, _) = get_as(&s, Some(&a), &path.replace("{}", &ida), tmpl).await;
        assert_eq!(st, 200, "A reads {path}");
    }
    // Listing: each sees only its own.
    let (_, la) = get_as(&s, Some(&a), "/v1/jobs", "/v1/jobs").await;
    let (_, lb) = get_as(&s, Some(&b), "/v1/jobs?status=succeeded", "/v1/jobs").await;
    let ids = |l: &Value| -> Vec<String> {
        l["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| j["id"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(ids(&la), vec![ida.clone()]);
    assert_eq!(ids(&lb), vec![idb.clone()]);
    // Resume from another key's job: no such job.
    let (st, _, p) = submit_as(
        &s,
        Some(&b),
        &json!({"iterations": 5, "init": {"job": ida}}),
        &[],
    )
    .await;
    assert_eq!((st, p["code"].as_str()), (422, Some("invalid_init")), "{p}");
    let (st, _, _) = submit_as(
        &s,
        Some(&a),
        &json!({"iterations": 5, "init": {"job": ida}}),
        &[],
    )
    .await;
    assert_eq!(st, 202, "A resumes its own job");
    // Cancel and delete: 404 for B, and A's job is untouched.
    let (st, _, p) = call(
        spec(),
        bearer(
            client().post(s.url(&format!("/v1/jobs/{ida}/cancel"))),
            Some(&b),
        ),
        "POST",
        "/v1/jobs/{id}/cancel",
    )
    .await;
    assert_eq!(
        (st, p.unwrap()["code"].clone()),
        (404, json!("job_not_found"))
    );
    let (st, _, _) = call(
        spec(),
        bearer(client().delete(s.url(&format!("/v1/jobs/{ida}"))), Some(&b)),
        "DELETE",
        "/v1/jobs/{id}",
    )
    .await;
    assert_eq!(st, 404);
    let (st, v) = get_as(&s, Some(&a), &format!("/v1/jobs/{ida}"), "/v1/jobs/{id}").await;
    assert_eq!((st, v["status"].as_str()), (200, Some("succeeded")));
    let (st, _, _) = call(
        spec(),
        bearer(client().delete(s.url(&format!("/v1/jobs/{ida}"))), Some(&a)),
        "DELETE",
        "/v1/jobs/{id}",
    )
    .await;
    assert_eq!(st, 204, "A deletes its own job");
    s.stop().await;
}

#[tokio::test]
async fn per_key_rate_limits_and_quotas_answer_429_with_retry_after() {
    let s = TestServer::start(|c| c.rate_limit = 1000).await;
    let slow = add_key(&s, "slow", Some(2), None).await;
    let other = add_key(&s, "other", Some(2), None).await;
    let quick = json!({"iterations": 0});
    for _ in 0..2 {
        assert_eq!(submit_as(&s, Some(&slow), &quick, &[]).await.0, 202);
    }
    let (st, h, p) = submit_as(&s, Some(&slow), &quick, &[]).await;
    assert_eq!((st, p["code"].as_str()), (429, Some("rate_limited")), "{p}");
    let wait: u64 = h["retry-after"].to_str().unwrap().parse().unwrap();
    assert!((1..=30).contains(&wait), "{wait}");
    assert_eq!(
        submit_as(&s, Some(&other), &quick, &[]).await.0,
        202,
        "another key has its own bucket"
    );

    let one = add_key(&s, "one", None, Some(1)).await;
    let long = json!({"iterations": 2000, "seed": 1, "time_limit": 30});
    let (st, _, j) = submit_as(&s, Some(&one), &long, &[]).await;
    assert_eq!(st, 202);
    let id = j["id"].as_str().unwrap().to_string();
    let (st, h, p) = submit_as(&s, Some(&one), &quick, &[]).await;
    assert_eq!(
        (st, p["code"].as_str()),
        (429, Some("quota_exceeded")),
        "{p}"
    );
    assert!(h.get("retry-after").is_some());
    let (st, _, _) = call(
        spec(),
        bearer(
            client().post(s.url(&format!("/v1/jobs/{id}/cancel"))),
            Some(&one),
        ),
        "POST",
        "/v1/jobs/{id}/cancel",
    )
    .await;
    assert!(st == 200 || st == 202, "{st}");
    assert_eq!(wait_done(&s, &one, &id).await["status"], "canceled");
    assert_eq!(
        submit_as(&s, Some(&one), &quick, &[]).await.0,
        202,
        "the quota frees up when the job ends"
    );
    s.stop().await;
}
