//! The studio page: `GET /` and its assets under `GET /assets/{hash}/{name}`, embedded in the
//! binary (`studio/` in the repository), so the service needs no files, no CDN and no build
//! step to show it.
//!
//! Owns [`ASSETS`] (the embedded files), [`page`] and [`asset`].
//!
//! Behaviour: the assets' URLs carry [`bundle_hash`], the SHA-256 of every asset (its first 16
//! hex digits), so a new binary's page never loads an old script from a cache: assets are
//! served `immutable` for a year, the page itself `no-cache` with an `ETag`. A request for an
//! asset under another hash, or for a name not embedded, is 404. Every response of the service
//! carries the strict headers of [`super::router`] (a Content-Security-Policy of
//! `default-src 'self'` with no inline script, and `X-Content-Type-Options: nosniff`).
//!
//! Limits: the page is plain ES modules with no build step (see `studio/README.md`); it speaks
//! only the public API, so it can do nothing a client of the API could not.

use axum::extract::Path;
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};
use std::sync::OnceLock;

use crate::service::problem::{Code, Problem};

/// The embedded assets: (name, content type, bytes).
pub const ASSETS: &[(&str, &str, &[u8])] = &[
    (
        "app.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../studio/app.js"),
    ),
    (
        "api.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../studio/api.js"),
    ),
    (
        "drawing.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../studio/drawing.js"),
    ),
    (
        "style.css",
        "text/css; charset=utf-8",
        include_bytes!("../../../studio/style.css"),
    ),
];

/// The page; `{{ASSETS}}` stands for the assets' folder URL.
const INDEX: &str = include_str!("../../../studio/index.html");

/// The first 16 hex digits of the SHA-256 over every asset's name and bytes.
pub fn bundle_hash() -> &'static str {
    static HASH: OnceLock<String> = OnceLock::new();
    HASH.get_or_init(|| {
        let mut h = Sha256::new();
        for (name, _, bytes) in ASSETS {
            h.update(name.as_bytes());
            h.update((bytes.len() as u64).to_le_bytes());
            h.update(bytes);
        }
        h.finalize()[..8]
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    })
}

fn index_html() -> &'static str {
    static HTML: OnceLock<String> = OnceLock::new();
    HTML.get_or_init(|| INDEX.replace("{{ASSETS}}", &format!("/assets/{}", bundle_hash())))
}

/// The page's ETag: the first 16 hex digits of the SHA-256 of the page as served (which
/// names the bundle hash, so it changes with any asset too).
fn page_etag() -> &'static str {
    static TAG: OnceLock<String> = OnceLock::new();
    TAG.get_or_init(|| {
        let digest = Sha256::digest(index_html().as_bytes());
        let hex: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
        format!("\"{hex}\"")
    })
}

/// `GET /`: the page.
pub(super) async fn page(headers: HeaderMap) -> Response {
    let etag = page_etag();
    let fresh = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag));
    let mut r = if fresh {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        (
            [(
                header::CONTENT_TYPE,
                HeaderValue::from_static("text/html; charset=utf-8"),
            )],
            index_html(),
        )
            .into_response()
    };
    let h = r.headers_mut();
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    if let Ok(v) = HeaderValue::from_str(etag) {
        h.insert(header::ETAG, v);
    }
    r
}

/// `GET /assets/{hash}/{name}`: an embedded asset of this binary.
pub(super) async fn asset(Path((hash, name)): Path<(String, String)>) -> Response {
    let found = (hash == bundle_hash())
        .then(|| ASSETS.iter().find(|(n, _, _)| *n == name))
        .flatten();
    match found {
        Some((_, ctype, bytes)) => (
            [
                (header::CONTENT_TYPE, HeaderValue::from_static(ctype)),
                (
                    header::CACHE_CONTROL,
                    HeaderValue::from_static("public, max-age=31536000, immutable"),
                ),
            ],
            *bytes,
        )
            .into_response(),
        None => {
            Problem::new(Code::NotFound, format!("no asset {name:?} in this build")).into_response()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_names_only_embedded_assets_under_the_bundle_hash() {
        let html = index_html();
        assert!(!html.contains("{{ASSETS}}"));
        let prefix = format!("/assets/{}/", bundle_hash());
        let mut named = 0;
        for part in html.split(&prefix).skip(1) {
            let name: String = part
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '.' || *c == '-')
                .collect();
            assert!(ASSETS.iter().any(|(n, _, _)| *n == name), "{name}");
            named += 1;
        }
        assert!(named >= 2, "the page loads its script and style");
        // No inline script: every <script> has a src.
        for tag in html.split("<script").skip(1) {
            let open = &tag[..tag.find('>').unwrap()];
            assert!(open.contains("src="), "inline script: <script{open}>");
        }
        assert_eq!(bundle_hash().len(), 16);
    }

    #[test]
    fn modules_import_only_embedded_modules() {
        for (name, _, bytes) in ASSETS.iter().filter(|(n, _, _)| n.ends_with(".js")) {
            let text = std::str::from_utf8(bytes).unwrap();
            for line in text.lines().filter(|l| l.starts_with("import ")) {
                let spec = line.split(['\'', '"']).nth(1).unwrap();
                let target = spec.trim_start_matches("./");
                assert!(
                    ASSETS.iter().any(|(n, _, _)| *n == target),
                    "{name} imports {spec}"
                );
            }
        }
    }
}
