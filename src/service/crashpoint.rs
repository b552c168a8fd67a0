//! Crash points for the crash tests: with `LINESPLAT_CRASH_AT=NAME` (or `NAME:K`, the K-th
//! time, 1 by default) the process kills itself with SIGKILL when it reaches the point `NAME`,
//! so a test can stop it at an exact step (a `kill -9` from outside only lands somewhere).
//!
//! Points, each between two writes whose order the crash safety rests on:
//! - `upload-stored`: an upload is in the blob store, its job row not yet committed;
//! - `upload-committed`: the job row is committed, the 202 not yet sent;
//! - `claimed`: a worker holds a job's lease, its fit has not started;
//! - `result-written`: the first result file of a job is stored, the job not yet succeeded;
//! - `sweep-deleted`: the retention sweep removed an expired job's row, not yet its files.
//!
//! Limits: only in builds with debug assertions (the dev and test profiles). In a release
//! build [`hit`] does nothing and the variable is never read.

/// Kills the process if `LINESPLAT_CRASH_AT` names this point and this is the K-th hit.
#[inline]
pub fn hit(name: &str) {
    #[cfg(debug_assertions)]
    armed::hit(name);
    #[cfg(not(debug_assertions))]
    let _ = name;
}

#[cfg(debug_assertions)]
mod armed {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::OnceLock;

    /// The point and the hit it fires on, parsed once.
    fn target() -> Option<&'static (String, usize)> {
        static T: OnceLock<Option<(String, usize)>> = OnceLock::new();
        T.get_or_init(|| {
            let v = std::env::var("LINESPLAT_CRASH_AT").ok()?;
            let (name, k) = match v.split_once(':') {
                Some((n, k)) => (n.to_string(), k.trim().parse().ok()?),
                None => (v, 1),
            };
            Some((name.trim().to_string(), k))
        })
        .as_ref()
    }

    pub fn hit(name: &str) {
        static HITS: AtomicUsize = AtomicUsize::new(0);
        let Some((want, k)) = target() else { return };
        if want != name || HITS.fetch_add(1, Ordering::SeqCst) + 1 != *k {
            return;
        }
        eprintln!("linesplat: crash point {name} reached: killing this process (SIGKILL)");
        let pid = std::process::id().to_string();
        let _ = std::process::Command::new("kill")
            .args(["-KILL", &pid])
            .status();
        // `kill` missing: die as abruptly.
        std::process::abort();
    }
}
