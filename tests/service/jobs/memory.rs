//! The fits' memory budget (`--fit-memory-mb`): two workers, two jobs that each need all of a
//! budget run one after the other; without the budget they run side by side.

use super::{submit, T};
use crate::support::service::*;
use linesplat::service::config::Config;
use serde_json::json;
use std::time::{Duration, Instant};

/// Submits a 512 px job with a 3 s fit and one with a 0.5 s fit, and reports whether the second
/// showed fit progress (its run began) while the first was still running, and whether it said
/// it was waiting for memory meanwhile.
async fn overlapped(tweak: impl FnOnce(&mut Config)) -> (bool, bool) {
    let spec = Spec::load();
    let s = TestServer::start(|c| {
        c.workers = 2;
        tweak(c);
    })
    .await;
    let c = client();
    let job = |limit: f64| {
        form(
            Some(png(512, 40, 99)),
            Some(&json!({"iterations": 2000, "seed": 1, "time_limit": limit})),
        )
    };
    let (st, _, a) = submit(&spec, &s, job(3.0), &[]).await;
    assert_eq!(st, 202, "{a}");
    let a = a["id"].as_str().unwrap().to_string();
    wait_job(&c, &s, &a, T, |v| !v["progress"].is_null()).await;
    let (st, _, b) = submit(&spec, &s, job(0.5), &[]).await;
    assert_eq!(st, 202, "{b}");
    let b = b["id"].as_str().unwrap().to_string();
    let t = Instant::now();
    let mut overlap = false;
    let mut waited = false;
    loop {
        let va = wait_job(&c, &s, &a, T, |_| true).await;
        let vb = wait_job(&c, &s, &b, T, |_| true).await;
        if terminal(&va) {
            break;
        }
        let stage = &vb["progress"]["stage"];
        waited |= stage == "waiting";
        overlap |= !stage.is_null() && stage != "waiting" && vb["kind"] == "image";
        assert!(t.elapsed() < T, "the first job did not end: {va}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let vb = wait_job(&c, &s, &b, T, terminal).await;
    assert_eq!(vb["status"], "succeeded", "the waiting job ran after: {vb}");
    (overlap, waited)
}

#[tokio::test]
async fn jobs_that_need_the_whole_memory_budget_run_one_at_a_time() {
    // A 512 px job's estimate: 16 MiB + 96 bytes a pixel = 40 MiB.
    let (overlap, waited) = overlapped(|c| c.fit_memory_mb = Some(40)).await;
    assert!(
        !overlap,
        "with a 40 MiB budget the second job waits for the first"
    );
    assert!(waited, "its progress says it waits for memory");
    let (overlap, waited) = overlapped(|c| c.fit_memory_mb = None).await;
    assert!(overlap, "without a budget two workers run two jobs at once");
    assert!(!waited, "nothing waits without a budget");
}
