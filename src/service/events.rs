//! Job events: the in-process [`Hub`] that wakes listeners when an event is committed, and the
//! Server-Sent Events stream of `GET /v1/jobs/{id}/events`.
//!
//! Every event (`status`, `progress`, `preview`, `error`, `done`) is first committed to the
//! database with a per-job sequence number (the SSE `id`), then published to the hub. A stream
//! sends what the database holds after the client's `Last-Event-ID` (so a reconnect replays
//! exactly what was missed, across restarts), then follows the hub; on a gap or a lagging
//! subscription it reads the database again, and it re-reads it on a timer too, so events
//! written by another process are not missed. The stream ends after `done`, when the job is
//! deleted, or at shutdown; keep-alive comments flow while it is idle.
//!
//! Several nodes (PostgreSQL): every appended event is also `NOTIFY`d; [`follow_other_nodes`]
//! `LISTEN`s and, for jobs someone on this node streams, reads the new events from the
//! database and publishes them to the hub, so a client on node A sees the progress of a job
//! running on node B as it happens.
//!
//! Limits: the hub is in memory and per process. Notifications sent while the listener
//! reconnects are lost; those events still arrive through the timed re-read (every keep-alive
//! interval). SQLite has no notifications (one process writes).

use super::store::StoredEvent;
use super::Shared;
use axum::response::sse::Event;
use std::collections::HashMap;
use std::convert::Infallible;
use std::sync::{Arc, Mutex};
use tokio::sync::{broadcast, mpsc};

/// Fan-out of committed events to live listeners, per job.
#[derive(Debug, Default)]
pub struct Hub {
    jobs: Mutex<HashMap<String, broadcast::Sender<StoredEvent>>>,
}

impl Hub {
    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, broadcast::Sender<StoredEvent>>> {
        self.jobs.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Listens to a job's future events.
    pub fn subscribe(&self, job: &str) -> broadcast::Receiver<StoredEvent> {
        self.lock()
            .entry(job.to_string())
            .or_insert_with(|| broadcast::channel(256).0)
            .subscribe()
    }

    /// Forgets a job's channel once nobody listens.
    pub fn unsubscribe(&self, job: &str) {
        let mut m = self.lock();
        if m.get(job).is_some_and(|tx| tx.receiver_count() == 0) {
            m.remove(job);
        }
    }

    /// Publishes committed events.
    pub fn publish(&self, events: &[StoredEvent]) {
        let mut m = self.lock();
        for e in events {
            if let Some(tx) = m.get(&e.job_id) {
                let _ = tx.send(e.clone());
                if tx.receiver_count() == 0 {
                    m.remove(&e.job_id);
                }
            }
        }
    }

    /// Whether someone on this node listens to `job`.
    pub fn has(&self, job: &str) -> bool {
        self.lock().contains_key(job)
    }

    /// Closes a job's channel (the job was deleted): listeners see the end.
    pub fn close(&self, job: &str) {
        self.lock().remove(job);
    }

    /// Number of jobs with live listeners.
    pub fn len(&self) -> usize {
        self.lock().len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Parses a notification payload `"JOB SEQ"`.
fn parse_note(payload: &str) -> Option<(&str, i64)> {
    let (job, seq) = payload.split_once(' ')?;
    Some((job, seq.parse().ok()?))
}

/// Publishes to this node's hub the events other nodes commit (PostgreSQL `LISTEN`), until
/// shutdown. Returns at once on SQLite.
pub async fn follow_other_nodes(shared: Arc<Shared>) {
    let mut shutdown = shared.shutdown_rx();
    let mut listener = loop {
        match shared.store.event_listener().await {
            Ok(Some(l)) => break l,
            Ok(None) => return,
            Err(e) => {
                tracing::warn!(error = %e, "listening for events failed; retrying");
                tokio::select! {
                    _ = tokio::time::sleep(std::time::Duration::from_secs(1)) => {}
                    _ = shutdown.changed() => return,
                }
            }
        }
    };
    loop {
        let note = tokio::select! {
            n = listener.recv() => n,
            _ = shutdown.changed() => return,
        };
        match note {
            Ok(n) => {
                let Some((job, seq)) = parse_note(n.payload()) else {
                    continue;
                };
                if !shared.hub.has(job) {
                    continue;
                }
                match shared.store.events_after(job, seq - 1).await {
                    Ok(evs) => shared.hub.publish(&evs),
                    Err(e) => tracing::warn!(job = %job, error = %e, "reading events failed"),
                }
            }
            Err(e) => {
                // PgListener reconnects on the next recv; the streams' timed re-read covers
                // what was missed meanwhile.
                tracing::warn!(error = %e, "event listener");
                tokio::time::sleep(std::time::Duration::from_millis(200)).await;
            }
        }
    }
}

fn sse_event(e: &StoredEvent) -> Event {
    Event::default()
        .id(e.seq.to_string())
        .event(e.kind.as_str())
        .data(e.data.as_str())
}

/// Feeds one SSE stream: replay after `last`, then live events, until `done`, deletion,
/// shutdown, or the client goes away.
pub async fn feed(
    shared: Arc<Shared>,
    job: String,
    mut last: i64,
    tx: mpsc::Sender<Result<Event, Infallible>>,
) {
    let mut rx = shared.hub.subscribe(&job);
    let mut shutdown = shared.shutdown_rx();
    let reread = shared.config.keepalive;
    'outer: loop {
        // Replay from the database.
        match shared.store.events_after(&job, last).await {
            Ok(evs) => {
                for e in evs {
                    if tx.send(Ok(sse_event(&e))).await.is_err() {
                        break 'outer;
                    }
                    last = e.seq;
                    if e.kind == "done" {
                        break 'outer;
                    }
                }
            }
            Err(e) => {
                tracing::warn!(job = %job, error = %e, "reading events failed");
            }
        }
        match shared.store.exists(&job).await {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => tracing::warn!(job = %job, error = %e, "checking job failed"),
        }
        // Follow live events until a gap, lag or timer sends us back to the database.
        loop {
            tokio::select! {
                r = rx.recv() => match r {
                    Ok(e) if e.seq <= last => {}
                    Ok(e) if e.seq == last + 1 => {
                        if tx.send(Ok(sse_event(&e))).await.is_err() {
                            break 'outer;
                        }
                        last = e.seq;
                        if e.kind == "done" {
                            break 'outer;
                        }
                    }
                    Ok(_) | Err(broadcast::error::RecvError::Lagged(_)) => continue 'outer,
                    Err(broadcast::error::RecvError::Closed) => {
                        // Deleted (or the channel was dropped): re-read, then re-subscribe.
                        rx = shared.hub.subscribe(&job);
                        continue 'outer;
                    }
                },
                _ = tokio::time::sleep(reread) => continue 'outer,
                _ = shutdown.changed() => break 'outer,
                _ = tx.closed() => break 'outer,
            }
        }
    }
    drop(rx);
    shared.hub.unsubscribe(&job);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(job: &str, seq: i64, kind: &str) -> StoredEvent {
        StoredEvent {
            job_id: job.into(),
            seq,
            kind: kind.into(),
            data: "{}".into(),
        }
    }

    #[test]
    fn notification_payloads_parse() {
        assert_eq!(parse_note("0190-ab 7"), Some(("0190-ab", 7)));
        assert_eq!(parse_note("0190-ab x"), None);
        assert_eq!(parse_note("nospace"), None);
    }

    #[tokio::test]
    async fn hub_delivers_per_job_and_forgets_idle_channels() {
        let hub = Hub::default();
        let mut a = hub.subscribe("a");
        let mut b = hub.subscribe("b");
        hub.publish(&[
            ev("a", 1, "status"),
            ev("b", 1, "status"),
            ev("a", 2, "done"),
        ]);
        assert_eq!(a.recv().await.unwrap().seq, 1);
        assert_eq!(a.recv().await.unwrap().kind, "done");
        assert_eq!(b.recv().await.unwrap().job_id, "b");
        assert!(b.try_recv().is_err());
        drop(a);
        hub.unsubscribe("a");
        assert_eq!(hub.len(), 1);
        hub.close("b");
        assert!(matches!(
            b.recv().await,
            Err(broadcast::error::RecvError::Closed)
        ));
        assert!(hub.is_empty());
        // Publishing to a job nobody listens to keeps nothing.
        hub.publish(&[ev("c", 1, "status")]);
        assert!(hub.is_empty());
    }
}
