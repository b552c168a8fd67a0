//! Webhooks: when a job that names a `webhook_url` ends (succeeded, failed or canceled), the
//! job resource (what `GET /v1/jobs/{id}` returns) is POSTed to that URL, signed as
//! [Standard Webhooks](https://www.standardwebhooks.com/) sign it, and retried with
//! exponential backoff until the receiver answers 2xx or the attempts are used up.
//!
//! Owns: the check of a job's URL against the allow-list ([`check_url`], at submission and
//! again at every try), the signature ([`sign`]), the address check at delivery
//! ([`is_internal`]), and the delivery loop ([`delivery_loop`]). The settings themselves (the
//! allow-list, the secret, tries and backoff) are [`super::webhook_config`]'s.
//!
//! Persistence: the store queues a delivery (`webhook_status = 'pending'`) in the same
//! transaction that ends the job (migration 0003), so none is lost to a crash or a restart.
//! The delivery loop of every node claims due deliveries from the database (one try each, the
//! claim being a lease on the row), so any node delivers any job's webhook; a try whose
//! node died is taken up again when its lease lapses. Each try runs in its own task with a
//! timeout, at most [`MAX_IN_FLIGHT`] at once per process: a slow or dead receiver never
//! holds up a worker or the end of a job.
//!
//! Headers: `webhook-id` (`job_<id>_<status>`, the same on every try, for the receiver to
//! deduplicate), `webhook-timestamp` (Unix seconds of the try) and `webhook-signature`
//! (`v1,<base64 HMAC-SHA256 of "{id}.{timestamp}.{body}">`, keyed with the decoded secret).
//!
//! Address safety: a URL's host must be on the allow-list (`host` or `host:port`, or
//! `*.domain` for its subdomains). At each try the host is resolved and the request is sent
//! only to the addresses checked (so DNS cannot rebind it in between); loopback, private,
//! link-local and other non-public addresses are refused unless the allow-list names the
//! host exactly (not through a `*.` entry). Redirects are not followed and proxies from the
//! environment are not used.
//!
//! Limits: plain `http` only unless built with the cargo feature `webhooks-https` (reqwest's
//! rustls client with the Mozilla roots compiled in; without it `https` URLs are refused at
//! submission; the tests cover plain http only); one secret (no rotation with several
//! signatures); the body of a try is the job resource at that moment (its `webhook.attempts`
//! counts the tries), so bodies of retries differ while their `webhook-id` does not; a try
//! cut off with its node still counts as one (if it was the last, the delivery fails); a node
//! without webhook settings delivers nothing, leaving pending deliveries to nodes with them.

pub use super::webhook_config::{AllowList, Match, Secret, WebhookConfig};

use super::clock::now_ms;
use super::jobs::job_view;
use super::problem::{Code, Problem};
use super::store::{JobRow, WebhookOutcome};
use super::webhook_config::bare_host;
use super::Shared;
use base64::Engine;
use hmac::{Hmac, Mac};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::time::Duration;

/// Most webhook tries in flight at once in one process.
pub const MAX_IN_FLIGHT: usize = 16;
/// Longest URL accepted.
pub const MAX_URL_LEN: usize = 2048;
/// Whether this build can send webhooks over https (cargo feature `webhooks-https`).
pub const HTTPS: bool = cfg!(feature = "webhooks-https");
/// How often the delivery loop looks for due deliveries (other nodes' jobs, retries).
const POLL: Duration = Duration::from_secs(1);

/// `v1,<base64 HMAC-SHA256 of "{id}.{timestamp}.{body}">`.
pub fn sign(secret: &Secret, id: &str, timestamp: i64, body: &[u8]) -> String {
    let Ok(mut mac) = Hmac::<sha2::Sha256>::new_from_slice(secret.bytes()) else {
        // HMAC takes keys of any length; this is never reached.
        return String::new();
    };
    mac.update(id.as_bytes());
    mac.update(b".");
    mac.update(timestamp.to_string().as_bytes());
    mac.update(b".");
    mac.update(body);
    let tag = mac.finalize().into_bytes();
    format!(
        "v1,{}",
        base64::engine::general_purpose::STANDARD.encode(tag)
    )
}

/// A URL checked against the allow-list: the URL, its host and port and how it matched.
#[derive(Clone, Debug)]
pub struct Checked {
    pub url: reqwest::Url,
    pub host: String,
    pub port: u16,
    pub matched: Match,
}

/// Checks a job's `webhook_url` (at submission, and again before each try).
pub fn check_url(cfg: &WebhookConfig, raw: &str) -> Result<Checked, Problem> {
    if cfg.allow.is_empty() || cfg.secret.is_none() {
        return Err(Problem::new(
            Code::WebhooksDisabled,
            "options.webhook_url: this server sends no webhooks (it has no webhook allow-list \
             and signing secret configured)",
        ));
    }
    let invalid =
        |m: String| Problem::new(Code::InvalidWebhookUrl, format!("options.webhook_url: {m}"));
    if raw.len() > MAX_URL_LEN {
        return Err(invalid(format!("longer than {MAX_URL_LEN} bytes")));
    }
    let url =
        reqwest::Url::parse(raw).map_err(|e| invalid(format!("{raw:?} is not a URL: {e}")))?;
    match url.scheme() {
        "http" => {}
        "https" if HTTPS => {}
        "https" => {
            return Err(invalid(
                "https is not supported by this build (built without the webhooks-https \
                 feature, webhooks go over plain http)"
                    .into(),
            ))
        }
        s => {
            return Err(invalid(format!(
                "scheme {s:?}: expected {}",
                if HTTPS { "http or https" } else { "http" }
            )))
        }
    }
    if !url.username().is_empty() || url.password().is_some() {
        return Err(invalid(
            "credentials in the URL are not accepted (the signature authenticates the sender)"
                .into(),
        ));
    }
    let Some(host) = url.host_str().map(str::to_string) else {
        return Err(invalid("the URL has no host".into()));
    };
    let Some(port) = url.port_or_known_default() else {
        return Err(invalid("the URL has no port".into()));
    };
    let Some(matched) = cfg.allow.matches(&host, port) else {
        return Err(Problem::new(
            Code::WebhookHostNotAllowed,
            format!("options.webhook_url: host {host}:{port} is not on this server's webhook allow-list"),
        ));
    };
    Ok(Checked {
        url,
        host,
        port,
        matched,
    })
}

/// Whether `ip` is not a public unicast address: loopback, private, link-local, shared (CGNAT),
/// unspecified, broadcast, multicast, documentation, benchmarking or reserved; IPv4 inside
/// IPv6 (mapped, compatible, NAT64) is judged as IPv4.
pub fn is_internal(ip: IpAddr) -> bool {
    match ip {
        IpAddr::V4(v4) => is_internal_v4(v4),
        IpAddr::V6(v6) => {
            if let Some(v4) = v6.to_ipv4_mapped() {
                return is_internal_v4(v4);
            }
            let s = v6.segments();
            // NAT64 (64:ff9b::/96) and IPv4-compatible (::a.b.c.d) addresses.
            if (s[0] == 0x64 && s[1] == 0xff9b && s[2..6] == [0; 4]) || s[..6] == [0; 6] {
                let v4 =
                    Ipv4Addr::new((s[6] >> 8) as u8, s[6] as u8, (s[7] >> 8) as u8, s[7] as u8);
                return v6.is_loopback() || v6.is_unspecified() || is_internal_v4(v4);
            }
            v6.is_loopback()
                || v6.is_unspecified()
                || v6.is_multicast()
                || v6.is_unique_local()
                || v6.is_unicast_link_local()
                || (s[0] & 0xffc0) == 0xfec0 // site-local (deprecated)
                || (s[0] == 0x2001 && s[1] == 0x0db8) // documentation
                || (s[0] == 0x2001 && s[1] < 0x0200) // IETF protocol assignments (Teredo, ...)
        }
    }
}

fn is_internal_v4(ip: Ipv4Addr) -> bool {
    let o = ip.octets();
    ip.is_private()
        || ip.is_loopback()
        || ip.is_link_local()
        || ip.is_unspecified()
        || ip.is_broadcast()
        || ip.is_multicast()
        || ip.is_documentation()
        || o[0] == 0 // "this network"
        || (o[0] == 100 && (o[1] & 0xc0) == 64) // shared address space 100.64/10
        || (o[0] == 192 && o[1] == 0 && o[2] == 0) // IETF protocol assignments
        || (o[0] == 198 && (o[1] & 0xfe) == 18) // benchmarking 198.18/15
        || o[0] >= 240 // reserved
}

/// The addresses a try may connect to: the host resolved, every address checked.
async fn addresses(c: &Checked) -> Result<Vec<SocketAddr>, String> {
    let bare = bare_host(&c.host).to_string();
    let addrs: Vec<SocketAddr> = match bare.parse::<IpAddr>() {
        Ok(ip) => vec![SocketAddr::new(ip, c.port)],
        Err(_) => tokio::net::lookup_host((bare.as_str(), c.port))
            .await
            .map_err(|e| format!("resolving {bare}: {e}"))?
            .collect(),
    };
    if addrs.is_empty() {
        return Err(format!("{bare} resolves to no address"));
    }
    if c.matched == Match::Wildcard {
        if let Some(a) = addrs.iter().find(|a| is_internal(a.ip())) {
            return Err(format!(
                "{bare} resolves to the internal address {}; only hosts the allow-list names \
                 exactly may",
                a.ip()
            ));
        }
    }
    Ok(addrs)
}

/// The error with its causes, for `last_error`.
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        let m = c.to_string();
        if !s.contains(&m) {
            s.push_str(": ");
            s.push_str(&m);
        }
        cur = c.source();
    }
    s
}

/// One try: Ok(()) on a 2xx answer. `Err((retryable, message))`.
async fn send(
    cfg: &WebhookConfig,
    secret: &Secret,
    checked: &Checked,
    msg_id: &str,
    body: Vec<u8>,
) -> Result<(), (bool, String)> {
    let addrs = addresses(checked).await.map_err(|e| (true, e))?;
    let mut b = reqwest::Client::builder()
        .no_proxy()
        .redirect(reqwest::redirect::Policy::none())
        .timeout(cfg.timeout)
        .connect_timeout(cfg.timeout)
        .pool_max_idle_per_host(0)
        .user_agent(concat!("linesplat/", env!("CARGO_PKG_VERSION")));
    let bare = bare_host(&checked.host);
    if bare.parse::<IpAddr>().is_err() {
        b = b.resolve_to_addrs(bare, &addrs);
    }
    let client = b
        .build()
        .map_err(|e| (true, format!("HTTP client: {}", chain(&e))))?;
    let ts = now_ms().div_euclid(1000);
    let sig = sign(secret, msg_id, ts, &body);
    let resp = client
        .post(checked.url.clone())
        .header("content-type", "application/json")
        .header("webhook-id", msg_id)
        .header("webhook-timestamp", ts.to_string())
        .header("webhook-signature", sig)
        .body(body)
        .send()
        .await
        .map_err(|e| {
            // Without the URL: its path or query may carry the receiver's secret, and the
            // message goes to the log and to the job's `last_error`.
            let m = if e.is_timeout() {
                format!("timed out after {:?}", cfg.timeout)
            } else {
                chain(&e.without_url())
            };
            (true, m)
        })?;
    let status = resp.status();
    if status.is_success() {
        Ok(())
    } else {
        Err((
            true,
            format!("the receiver answered HTTP {}", status.as_u16()),
        ))
    }
}

/// The `webhook-id` of a job's delivery: the same on every try.
pub fn message_id(row: &JobRow) -> String {
    format!("job_{}_{}", row.id, row.status)
}

/// One claimed try of `row`'s delivery, its outcome recorded.
async fn deliver(shared: Arc<Shared>, row: JobRow) {
    let cfg = &shared.config.webhooks;
    let attempt = row.webhook_attempts;
    let url = row.webhook_url.clone().unwrap_or_default();
    let result = match (&cfg.secret, check_url(cfg, &url)) {
        // The last try was claimed but cut off (its node stopped): none is left.
        _ if attempt > i64::from(cfg.attempts) => Err((
            false,
            "no try left (the last one was cut off when its node stopped)".into(),
        )),
        (Some(secret), Ok(checked)) => {
            let body = serde_json::to_vec(&job_view(&row)).unwrap_or_default();
            let id = message_id(&row);
            // The whole try is bounded, resolving included.
            match tokio::time::timeout(cfg.timeout, send(cfg, secret, &checked, &id, body)).await {
                Ok(r) => r,
                Err(_) => Err((true, format!("timed out after {:?}", cfg.timeout))),
            }
        }
        (_, Err(p)) => Err((false, format!("refused: {}", p.detail))),
        (None, Ok(_)) => Err((false, "refused: no signing secret configured".into())),
    };
    let outcome = match result {
        Ok(()) => WebhookOutcome::Delivered,
        Err((true, error)) if attempt < i64::from(cfg.attempts) => WebhookOutcome::Retry {
            after: cfg.backoff_after(attempt),
            error,
        },
        Err((_, error)) => WebhookOutcome::Failed { error },
    };
    match &outcome {
        WebhookOutcome::Delivered => {
            shared.metrics.inc("linesplat_webhooks_delivered_total");
            tracing::info!(job = %row.id, attempt, "webhook delivered");
        }
        WebhookOutcome::Retry { after, error } => {
            tracing::warn!(job = %row.id, attempt, %error, retry_in = ?after, "webhook try failed");
            let shared = shared.clone();
            let after = *after;
            tokio::spawn(async move {
                tokio::time::sleep(after).await;
                shared.webhook_wake.notify_one();
            });
        }
        WebhookOutcome::Failed { error } => {
            shared.metrics.inc("linesplat_webhooks_failed_total");
            tracing::warn!(job = %row.id, attempt, %error, "webhook failed; no try left");
        }
    }
    match shared
        .store
        .webhook_outcome(&row.id, attempt, &outcome)
        .await
    {
        Ok(true) => {}
        Ok(false) => {
            tracing::info!(job = %row.id, attempt, "webhook outcome not recorded (job gone or try taken over)")
        }
        Err(e) => tracing::warn!(job = %row.id, attempt, error = %e, "recording a webhook outcome"),
    }
}

/// Claims due deliveries and runs each try in its own task, until shutdown (tries in
/// flight are then dropped; their leases lapse and a later start or another node retries).
pub async fn delivery_loop(shared: Arc<Shared>) {
    let cfg = &shared.config.webhooks;
    if !cfg.enabled() {
        return;
    }
    // A claim outlives the longest try, so no second try starts while one may be in flight.
    let lease = cfg.timeout.saturating_mul(2) + Duration::from_secs(5);
    tracing::info!(
        attempts = cfg.attempts,
        backoff = ?cfg.backoff,
        timeout = ?cfg.timeout,
        "webhooks on"
    );
    let mut shutdown = shared.shutdown_rx();
    let mut tasks = tokio::task::JoinSet::new();
    loop {
        if shared.shutting_down() {
            break;
        }
        while tasks.try_join_next().is_some() {}
        while tasks.len() < MAX_IN_FLIGHT {
            match shared.store.claim_webhook(lease).await {
                Ok(Some(row)) => {
                    tasks.spawn(deliver(shared.clone(), row));
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = %e, "claiming webhook deliveries");
                    break;
                }
            }
        }
        tokio::select! {
            _ = shared.webhook_wake.notified() => {}
            _ = tokio::time::sleep(POLL) => {}
            _ = tasks.join_next(), if !tasks.is_empty() => {}
            _ = shutdown.wait_for(|s| *s) => break,
        }
    }
    tasks.shutdown().await;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn list(e: &[&str]) -> AllowList {
        AllowList::parse(&e.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn signature_matches_the_standard_webhooks_example() {
        // The example of the Standard Webhooks reference libraries.
        let s = Secret::parse("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw").unwrap();
        let sig = sign(
            &s,
            "msg_p5jXN8AQM9LWM0D4loKWxJek",
            1614265330,
            br#"{"test": 2432232314}"#,
        );
        assert_eq!(sig, "v1,g0hM9SsE+OTPJTGt/tmIKtSyZlE3uFJELVlNIOLJ1OE=");
    }

    #[test]
    fn urls_are_checked() {
        let cfg = WebhookConfig {
            allow: list(&["hooks.example.com", "*.corp.example"]),
            secret: Some(Secret::parse("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw").unwrap()),
            ..WebhookConfig::default()
        };
        let code = |u: &str| check_url(&cfg, u).map(|c| c.matched).map_err(|p| p.code);
        assert_eq!(code("http://hooks.example.com/x?y=1"), Ok(Match::Exact));
        assert_eq!(code("http://a.corp.example:8080/"), Ok(Match::Wildcard));
        assert_eq!(
            code("http://169.254.169.254/"),
            Err(Code::WebhookHostNotAllowed)
        );
        assert_eq!(
            code("ftp://hooks.example.com/"),
            Err(Code::InvalidWebhookUrl)
        );
        assert_eq!(
            code("https://hooks.example.com/").is_ok(),
            HTTPS,
            "https only with the webhooks-https feature"
        );
        assert_eq!(
            code("http://u:p@hooks.example.com/"),
            Err(Code::InvalidWebhookUrl)
        );
        assert_eq!(code("not a url"), Err(Code::InvalidWebhookUrl));
        let off = WebhookConfig::default();
        assert_eq!(
            check_url(&off, "http://hooks.example.com/")
                .unwrap_err()
                .code,
            Code::WebhooksDisabled
        );
    }

    #[test]
    fn internal_addresses() {
        for ip in [
            "127.0.0.1",
            "10.1.2.3",
            "172.16.0.1",
            "192.168.1.1",
            "169.254.169.254",
            "0.0.0.0",
            "100.64.0.1",
            "255.255.255.255",
            "224.0.0.1",
            "::1",
            "::",
            "fe80::1",
            "fd00::1",
            "::ffff:127.0.0.1",
            "::ffff:10.0.0.1",
            "64:ff9b::a00:1",
            "ff02::1",
        ] {
            assert!(is_internal(ip.parse().unwrap()), "{ip}");
        }
        for ip in [
            "93.184.216.34",
            "8.8.8.8",
            "2606:4700::1111",
            "::ffff:8.8.8.8",
        ] {
            assert!(!is_internal(ip.parse().unwrap()), "{ip}");
        }
    }

    #[tokio::test]
    async fn internal_addresses_need_a_host_named_exactly() {
        let url = reqwest::Url::parse("http://localhost:9/").unwrap();
        let mut c = Checked {
            url,
            host: "localhost".into(),
            port: 9,
            matched: Match::Wildcard,
        };
        let e = addresses(&c).await.unwrap_err();
        assert!(e.contains("internal address"), "{e}");
        c.matched = Match::Exact;
        let a = addresses(&c).await.unwrap();
        assert!(
            a.iter().all(|a| a.ip().is_loopback() && a.port() == 9),
            "{a:?}"
        );
        c.host = "[::1]".into();
        assert_eq!(
            addresses(&c).await.unwrap(),
            vec!["[::1]:9".parse().unwrap()]
        );
    }
}
