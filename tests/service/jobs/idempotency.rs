//! Idempotency-Key: the same body gives the same job and another body a 422, and two
//! submissions racing with one key make one job.

use super::submit;
use crate::support::service::*;
use serde_json::{json, Value};
use std::time::Duration;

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
        clip: None,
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
