//! In-process counters and histograms, written in the Prometheus text format by `/metrics`.
//!
//! Job-state gauges and the queue depth are read from the database at scrape time (so they are
//! true across restarts and processes); durations and counters are kept here since the process
//! started. Histograms have fixed buckets (seconds).
//!
//! Limits: no label cardinality beyond job status and HTTP status class; counters reset when
//! the process restarts (as Prometheus expects of a counter).

use std::fmt::Write;
use std::sync::Mutex;
use std::time::Duration;

/// A cumulative histogram with fixed upper bounds.
#[derive(Debug)]
pub struct Histogram {
    bounds: &'static [f64],
    inner: Mutex<HistInner>,
}

#[derive(Debug, Default, Clone)]
struct HistInner {
    counts: Vec<u64>,
    sum: f64,
    count: u64,
}

impl Histogram {
    pub fn new(bounds: &'static [f64]) -> Self {
        Histogram {
            bounds,
            inner: Mutex::new(HistInner {
                counts: vec![0; bounds.len()],
                ..HistInner::default()
            }),
        }
    }

    pub fn observe(&self, d: Duration) {
        let v = d.as_secs_f64();
        let mut h = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = self.bounds.iter().position(|&b| v <= b) {
            h.counts[i] += 1;
        }
        h.sum += v;
        h.count += 1;
    }

    /// Mean of the observations, seconds.
    pub fn mean(&self) -> Option<f64> {
        let h = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        (h.count > 0).then(|| h.sum / h.count as f64)
    }

    pub fn count(&self) -> u64 {
        self.inner.lock().unwrap_or_else(|e| e.into_inner()).count
    }

    fn write(&self, out: &mut String, name: &str, help: &str) {
        let h = self.inner.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let _ = writeln!(out, "# HELP {name} {help}");
        let _ = writeln!(out, "# TYPE {name} histogram");
        let mut cum = 0;
        for (b, c) in self.bounds.iter().zip(&h.counts) {
            cum += c;
            let _ = writeln!(out, "{name}_bucket{{le=\"{b}\"}} {cum}");
        }
        let _ = writeln!(out, "{name}_bucket{{le=\"+Inf\"}} {}", h.count);
        let _ = writeln!(out, "{name}_sum {}", h.sum);
        let _ = writeln!(out, "{name}_count {}", h.count);
    }
}

const JOB_BOUNDS: &[f64] = &[
    0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0,
];
const ITER_BOUNDS: &[f64] = &[
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0,
];
const HTTP_BOUNDS: &[f64] = &[0.001, 0.0025, 0.005, 0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 1.0];

/// The service's metrics.
#[derive(Debug)]
pub struct Metrics {
    /// Claim to end of a job's run (one attempt).
    pub job_duration: Histogram,
    /// Submission to first claim.
    pub queue_wait: Histogram,
    /// One fitting iteration.
    pub iteration_duration: Histogram,
    /// Handling time of API requests (SSE streams excluded).
    pub http_duration: Histogram,
    /// Client connections open now (the accept loop counts them).
    pub open_connections: std::sync::atomic::AtomicUsize,
    counters: Mutex<Vec<(String, u64)>>,
}

impl Default for Metrics {
    fn default() -> Self {
        Metrics {
            job_duration: Histogram::new(JOB_BOUNDS),
            queue_wait: Histogram::new(JOB_BOUNDS),
            iteration_duration: Histogram::new(ITER_BOUNDS),
            http_duration: Histogram::new(HTTP_BOUNDS),
            open_connections: Default::default(),
            counters: Mutex::new(Vec::new()),
        }
    }
}

impl Metrics {
    /// Adds one to the counter with this full series name (`name{labels}`).
    pub fn inc(&self, series: &str) {
        let mut c = self.counters.lock().unwrap_or_else(|e| e.into_inner());
        match c.iter_mut().find(|e| e.0 == series) {
            Some(e) => e.1 += 1,
            None => c.push((series.to_string(), 1)),
        }
    }

    /// The text exposition, with the database gauges given.
    pub fn render(&self, jobs_by_state: &[(String, i64)], workers: usize, busy: usize) -> String {
        let mut out = String::new();
        let _ = writeln!(out, "# HELP linesplat_jobs Jobs in each state.");
        let _ = writeln!(out, "# TYPE linesplat_jobs gauge");
        for (s, n) in jobs_by_state {
            let _ = writeln!(out, "linesplat_jobs{{state=\"{s}\"}} {n}");
        }
        let queued = jobs_by_state
            .iter()
            .find(|e| e.0 == "queued")
            .map_or(0, |e| e.1);
        let _ = writeln!(
            out,
            "# HELP linesplat_queue_depth Jobs waiting for a worker."
        );
        let _ = writeln!(out, "# TYPE linesplat_queue_depth gauge");
        let _ = writeln!(out, "linesplat_queue_depth {queued}");
        let _ = writeln!(
            out,
            "# HELP linesplat_http_connections Client connections open now."
        );
        let _ = writeln!(out, "# TYPE linesplat_http_connections gauge");
        let _ = writeln!(
            out,
            "linesplat_http_connections {}",
            self.open_connections
                .load(std::sync::atomic::Ordering::Relaxed)
        );
        let _ = writeln!(out, "# HELP linesplat_workers Worker pool size.");
        let _ = writeln!(out, "# TYPE linesplat_workers gauge");
        let _ = writeln!(out, "linesplat_workers {workers}");
        let _ = writeln!(out, "# HELP linesplat_workers_busy Workers running a job.");
        let _ = writeln!(out, "# TYPE linesplat_workers_busy gauge");
        let _ = writeln!(out, "linesplat_workers_busy {busy}");
        self.job_duration.write(
            &mut out,
            "linesplat_job_duration_seconds",
            "Run time of one job attempt, claim to end.",
        );
        self.queue_wait.write(
            &mut out,
            "linesplat_job_queue_wait_seconds",
            "Time from submission to a worker's claim.",
        );
        self.iteration_duration.write(
            &mut out,
            "linesplat_iteration_duration_seconds",
            "Duration of one fitting iteration.",
        );
        self.http_duration.write(
            &mut out,
            "linesplat_http_request_duration_seconds",
            "Handling time of API requests (event streams excluded).",
        );
        let mut counters = self
            .counters
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        counters.sort();
        let mut last_name = "";
        for (series, n) in &counters {
            let name = series.split('{').next().unwrap_or(series);
            if name != last_name {
                let _ = writeln!(out, "# TYPE {name} counter");
            }
            let _ = writeln!(out, "{series} {n}");
            last_name = name;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_is_cumulative_and_counters_sum() {
        let m = Metrics::default();
        m.iteration_duration.observe(Duration::from_micros(300));
        m.iteration_duration.observe(Duration::from_millis(3));
        m.iteration_duration.observe(Duration::from_secs(5));
        m.inc("linesplat_jobs_finished_total{status=\"succeeded\"}");
        m.inc("linesplat_jobs_finished_total{status=\"succeeded\"}");
        let t = m.render(&[("queued".into(), 4), ("running".into(), 1)], 2, 1);
        assert!(t.contains("linesplat_iteration_duration_seconds_bucket{le=\"0.0005\"} 1\n"));
        assert!(t.contains("linesplat_iteration_duration_seconds_bucket{le=\"0.005\"} 2\n"));
        assert!(t.contains("linesplat_iteration_duration_seconds_bucket{le=\"+Inf\"} 3\n"));
        assert!(t.contains("linesplat_iteration_duration_seconds_count 3\n"));
        assert!(t.contains("linesplat_queue_depth 4\n"));
        assert!(t.contains("linesplat_jobs_finished_total{status=\"succeeded\"} 2\n"));
        assert_eq!(
            t.matches("# TYPE linesplat_jobs_finished_total counter")
                .count(),
            1
        );
    }
}
