//! Helpers shared by the test crates (each crate takes the whole module; what one crate does
//! not use is dead code there, hence the `allow`).
//!
//! - [`cross`]: the "+" drawing of the learned-cue tests and the checks on the strokes found.
//! - [`service`] (feature `service`): a real server on 127.0.0.1 over SQLite or PostgreSQL,
//!   test drawings, an SSE reader and the OpenAPI validator of the service tests.

#![allow(dead_code)]

pub mod cross;
#[cfg(feature = "service")]
pub mod service;
