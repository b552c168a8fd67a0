//! The HTTP service (feature `service`) in one test binary, each test against servers of its
//! own (127.0.0.1, free ports, temporary directories): the jobs API and its OpenAPI contract,
//! API keys and tenants, webhooks, crash safety and several nodes with the real binary, the
//! studio page in headless Chromium, secrets kept out of logs and answers, the health probe, and
//! (feature `s3`) the S3-compatible blob store.
//!
//! On SQLite by default; with `LINESPLAT_TEST_DATABASE_URL=postgres://...` every server makes a
//! PostgreSQL database of its own (the multi-node test needs it and says it is skipped
//! without it). The S3 tests need moto_server (see s3.rs): `cargo test --features s3 --test
//! service s3::`.

#![cfg(feature = "service")]

#[path = "../support/mod.rs"]
mod support;

mod auth;
mod crash;
mod crash_points;
mod fuzz;
mod healthcheck;
mod jobs;
mod multinode;
#[cfg(feature = "s3")]
mod s3;
mod secrets;
mod studio;
mod webhooks;
