//! Every difference between the SQLite and the PostgreSQL SQL of the store, in one place; the
//! queries in [`super`] are shared text with `$N` placeholders (sqlx binds `$N` by number on
//! SQLite too), `TRUE`/`FALSE` literals and `CAST(.. AS ..)`, which both databases read alike.
//!
//! Limits: only what the store's queries need; new queries must keep to the common subset or
//! add their variant here.

/// The SQL that differs between the databases.
#[derive(Debug)]
pub struct Dialect {
    /// Name in logs and errors.
    pub name: &'static str,
    /// Opens a transaction that writes. SQLite: `BEGIN IMMEDIATE` takes the write lock at
    /// once, so two writers never deadlock on a lock upgrade (and SQLite writers are
    /// serialized anyway). PostgreSQL: a plain read-committed transaction; rows are locked
    /// by [`Dialect::lock`].
    pub begin: &'static str,
    /// Appended to a `SELECT` of job rows a transaction then changes: PostgreSQL locks them
    /// (`FOR UPDATE`), so every transaction that appends events to a job holds the job's row
    /// and per-job sequence numbers never collide. SQLite needs nothing (one writer).
    pub lock: &'static str,
    /// Appended to the `SELECT` of the queue head and of expired leases: PostgreSQL skips
    /// rows another node holds (`FOR UPDATE SKIP LOCKED`), so many workers on many nodes
    /// claim different jobs without waiting on each other.
    pub skip_locked: &'static str,
    /// Run after each appended event with `"JOB SEQ"` bound: PostgreSQL `NOTIFY`s the
    /// channel [`EVENTS_CHANNEL`] (delivered at commit), so SSE streams on every node learn
    /// of the event at once. SQLite has no other node to tell.
    pub notify: Option<&'static str>,
}

/// The `LISTEN`/`NOTIFY` channel of committed job events (PostgreSQL).
pub const EVENTS_CHANNEL: &str = "linesplat_events";

pub const SQLITE: Dialect = Dialect {
    name: "SQLite",
    begin: "BEGIN IMMEDIATE",
    lock: "",
    skip_locked: "",
    notify: None,
};

pub const POSTGRES: Dialect = Dialect {
    name: "PostgreSQL",
    begin: "BEGIN",
    lock: " FOR UPDATE",
    skip_locked: " FOR UPDATE SKIP LOCKED",
    notify: Some("SELECT pg_notify('linesplat_events', $1)"),
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_notify_statement_names_the_channel() {
        assert!(POSTGRES.notify.unwrap().contains(EVENTS_CHANNEL));
        assert!(SQLITE.notify.is_none() && SQLITE.lock.is_empty());
    }
}
