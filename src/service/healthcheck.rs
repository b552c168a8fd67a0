//! `linesplat healthcheck`: asks a running `linesplat serve` on this machine whether it is ready
//! (`GET /readyz`) and exits 0 when it answers 200, 1 otherwise, with one line saying why. It is
//! the container image's health probe, so the image needs no curl.
//!
//! The address is the server's own `--addr` / `LINESPLAT_ADDR`: an unspecified address
//! (`0.0.0.0`, `[::]`) is asked on its loopback. Limits: plain http only (the service serves no
//! TLS itself), and API keys are not needed (`/readyz` is open).

use super::ServeError;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::time::Duration;

/// `linesplat healthcheck`.
#[derive(Clone, Debug, clap::Args)]
pub struct HealthcheckArgs {
    /// The server's listen address, as given to `linesplat serve`.
    #[arg(long, env = "LINESPLAT_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Seconds to wait for the answer.
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
}

/// The URL the probe asks for a server listening on `addr`.
pub fn readyz_url(addr: SocketAddr) -> String {
    let ip = match addr.ip() {
        IpAddr::V4(ip) if ip.is_unspecified() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V6(ip) if ip.is_unspecified() => IpAddr::V6(Ipv6Addr::LOCALHOST),
        ip => ip,
    };
    format!("http://{}/readyz", SocketAddr::new(ip, addr.port()))
}

/// Asks once; `Ok` when the server answered 200.
pub fn run_cli(args: &HealthcheckArgs) -> Result<(), ServeError> {
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        return Err(ServeError::Config(format!(
            "--timeout must be a positive number of seconds, not {}",
            args.timeout
        )));
    }
    let url = readyz_url(args.addr);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| ServeError::Runtime(format!("healthcheck: no async runtime: {e}")))?;
    runtime.block_on(async {
        let client = reqwest::Client::builder()
            .timeout(Duration::from_secs_f64(args.timeout))
            .build()
            .map_err(|e| ServeError::Runtime(format!("healthcheck: no HTTP client: {e}")))?;
        let response = client.get(&url).send().await.map_err(|e| {
            ServeError::Runtime(format!("not ready: GET {url} failed: {}", chain(&e)))
        })?;
        let status = response.status();
        if status == reqwest::StatusCode::OK {
            println!("ready: GET {url} answered {status}");
            Ok(())
        } else {
            let body = response.text().await.unwrap_or_default();
            let body: String = body.chars().take(300).collect();
            Err(ServeError::Runtime(format!(
                "not ready: GET {url} answered {status}: {}",
                body.trim()
            )))
        }
    })
}

/// An error with its causes, `outer: inner: ...` (reqwest's own message names no cause).
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unspecified_addresses_are_asked_on_their_loopback() {
        assert_eq!(
            readyz_url("0.0.0.0:8080".parse().unwrap()),
            "http://127.0.0.1:8080/readyz"
        );
        assert_eq!(
            readyz_url("[::]:9000".parse().unwrap()),
            "http://[::1]:9000/readyz"
        );
        assert_eq!(
            readyz_url("10.1.2.3:80".parse().unwrap()),
            "http://10.1.2.3:80/readyz"
        );
    }
}
