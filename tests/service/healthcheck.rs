//! `linesplat healthcheck`, the container image's probe: exit 0 against a ready server, 1 with
//! "not ready" where nothing answers, 2 for a bad flag.

use crate::support::service::*;

async fn healthcheck(args: &[&str]) -> std::process::Output {
    tokio::process::Command::new(env!("CARGO_BIN_EXE_linesplat"))
        .arg("healthcheck")
        .args(args)
        .env_remove("LINESPLAT_ADDR")
        .output()
        .await
        .expect("run linesplat healthcheck")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn healthcheck_exits_0_when_ready_and_1_when_nothing_answers() {
    let s = TestServer::start(|_| {}).await;
    let addr = s.base.trim_start_matches("http://").to_string();
    let ok = healthcheck(&["--addr", &addr]).await;
    assert!(ok.status.success(), "{ok:?}");
    assert!(
        String::from_utf8_lossy(&ok.stdout).contains("ready: GET"),
        "{ok:?}"
    );
    // Listening on 0.0.0.0 is asked on 127.0.0.1.
    let port = addr.rsplit(':').next().unwrap();
    let any = healthcheck(&["--addr", &format!("0.0.0.0:{port}")]).await;
    assert!(any.status.success(), "{any:?}");
    s.stop().await;

    let gone = healthcheck(&["--addr", &addr, "--timeout", "2"]).await;
    assert_eq!(gone.status.code(), Some(1), "{gone:?}");
    let err = String::from_utf8_lossy(&gone.stderr);
    assert!(
        err.contains("not ready") && err.contains("/readyz"),
        "{err}"
    );

    let bad = healthcheck(&["--addr", &addr, "--timeout", "0"]).await;
    assert_eq!(bad.status.code(), Some(2), "{bad:?}");
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--timeout"));
}
