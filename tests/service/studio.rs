//! The studio page in a real browser: `tests/browser/studio.mjs` drives Debian's headless
//! Chromium (through playwright-core, with no browser download) against a server of this
//! test, uploads `examples/drawing.png`, edits the result and continues fitting (see that
//! script for each check), and on a second server with an API key checks the token prompt.
//! Screenshots of the live fit and of the inspect view go to
//! `target/studio/`.
//!
//! Needs `node`, `tests/browser/node_modules` (`npm ci --prefix tests/browser`) and Chromium
//! (`/usr/bin/chromium`, or `LINESPLAT_TEST_CHROMIUM`); without them the test says it is
//! skipped, except under `CI=true` or `LINESPLAT_TEST_BROWSER=required` (`.ci/run` sets it),
//! where it fails. The page's headers and assets are also
//! checked here without a browser.

use crate::support::service::*;

/// The test must run (CI, or `LINESPLAT_TEST_BROWSER=required`, which `.ci/run` sets).
fn required() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
        || std::env::var("LINESPLAT_TEST_BROWSER").is_ok_and(|v| v == "required")
}

fn chromium() -> Option<String> {
    std::env::var("LINESPLAT_TEST_CHROMIUM")
        .ok()
        .filter(|p| !p.is_empty())
        .or_else(|| {
            ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
                .iter()
                .find(|p| std::path::Path::new(p).exists())
                .map(|p| p.to_string())
        })
}

#[tokio::test]
async fn the_page_and_its_assets_carry_strict_headers() {
    let s = TestServer::start(|_| {}).await;
    let c = client();
    let r = c.get(s.url("/")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let h = r.headers().clone();
    let csp = h["content-security-policy"].to_str().unwrap().to_string();
    assert!(csp.starts_with("default-src 'self'"), "{csp}");
    assert!(
        !csp.contains("unsafe-inline") && !csp.contains("unsafe-eval"),
        "{csp}"
    );
    assert_eq!(h["x-content-type-options"], "nosniff");
    assert_eq!(h["cache-control"], "no-cache");
    let etag = h["etag"].to_str().unwrap().to_string();
    let html = r.text().await.unwrap();
    let hash = linesplat::service::http::studio::bundle_hash();
    assert!(html.contains(&format!("/assets/{hash}/app.js")), "{html}");
    // The page again with its ETag: 304.
    let again = c
        .get(s.url("/"))
        .header("if-none-match", &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), 304);
    // Every embedded asset under the bundle hash, immutable; another hash is 404.
    for (name, ctype, bytes) in linesplat::service::http::studio::ASSETS {
        let r = c
            .get(s.url(&format!("/assets/{hash}/{name}")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{name}");
        assert_eq!(r.headers()["content-type"], *ctype);
        assert!(r.headers()["cache-control"]
            .to_str()
            .unwrap()
            .contains("immutable"));
        assert_eq!(r.headers()["x-content-type-options"], "nosniff");
        assert_eq!(&r.bytes().await.unwrap()[..], *bytes, "{name}");
    }
    let stale = c
        .get(s.url("/assets/0000000000000000/app.js"))
        .send()
        .await
        .unwrap();
    assert_eq!(stale.status(), 404);
    // API responses carry the headers too.
    let r = c.get(s.url("/v1/jobs")).send().await.unwrap();
    assert_eq!(r.headers()["x-content-type-options"], "nosniff");
    assert!(r.headers().contains_key("content-security-policy"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn studio_page_end_to_end_in_headless_chromium() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let modules = root.join("tests/browser/node_modules/playwright-core");
    let node_ok = std::process::Command::new("node")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    let missing = match (node_ok, modules.exists(), chromium()) {
        (false, _, _) => Some("node is not installed"),
        (_, false, _) => {
            Some("tests/browser/node_modules is missing (npm ci --prefix tests/browser)")
        }
        (_, _, None) => Some("Chromium is not installed (apt-get install chromium)"),
        _ => None,
    };
    if let Some(why) = missing {
        assert!(!required(), "the browser test cannot run under CI: {why}");
        say(&format!(
            "skipped studio_page_end_to_end_in_headless_chromium: {why}"
        ));
        return;
    }
    let s = TestServer::start(|c| c.workers = 2).await;
    let keyed = TestServer::start(|_| {}).await;
    let (row, token) = linesplat::service::auth::new_key("studio", None, None);
    keyed.shared.store.add_key(&row).await.expect("add key");
    tokio::time::sleep(linesplat::service::auth::MODE_TTL + std::time::Duration::from_millis(100))
        .await;
    let shots = root.join("target/studio");
    std::fs::create_dir_all(&shots).unwrap();
    // A drawing that takes long enough to fit for a reload and a cancel in the middle.
    let large = s.dir.path().join("large.png");
    std::fs::write(&large, png(768, 24, 5)).unwrap();
    let clip = s.dir.path().join("clip.gif");
    std::fs::write(
        &clip,
        animated_gif(&[png(160, 4, 11), png(160, 4, 12), png(160, 4, 13)]),
    )
    .unwrap();
    let mut cmd = tokio::process::Command::new("node");
    cmd.arg(root.join("tests/browser/studio.mjs"))
        .env("STUDIO_URL", s.url("/"))
        .env("STUDIO_EXAMPLE", root.join("examples/drawing.png"))
        .env("STUDIO_SHOTS", &shots)
        .env("STUDIO_CHROMIUM", chromium().unwrap())
        .env("STUDIO_TMP", s.dir.path())
        .env("STUDIO_LARGE", &large)
        .env("STUDIO_CLIP", &clip)
        .env("STUDIO_KEYED_URL", keyed.url("/"))
        .env("STUDIO_TOKEN", &token)
        .kill_on_drop(true);
    let out = tokio::time::timeout(std::time::Duration::from_secs(240), cmd.output())
        .await
        .expect("the browser test ran past 240 s")
        .expect("run node");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    say(&text);
    assert!(out.status.success(), "studio.mjs failed:\n{text}");
    assert!(text.contains("studio: all checks passed"), "{text}");
    s.stop().await;
    keyed.stop().await;
}
