//! The pools of packs and expansions ([`Pool`]): objects kept for the next caller to refill.
//!
//! Owns: [`Pool`] and its bounds, [`POOL_MAX`] objects and [`POOL_BYTES`] of heap each.
//!
//! Behaviour: fresh vectors of a pack's or an expansion's size come from the kernel page by
//! page, and those page faults cost more than the packing itself, so the scheduler gives
//! each job's pack back after its batch and callers their expansion after the adjoint; a
//! refilled object keeps its memory.
//!
//! Limits: a pool that is full (by count or bytes) drops what it is given; a poisoned lock
//! makes `take` hand out a fresh object and `give` drop it.

use std::sync::Mutex;

/// Most packs, and most expansions, kept for reuse.
pub(super) const POOL_MAX: usize = 16;
/// Most memory the kept packs, and the kept expansions, may hold (a pack at 512 px / 100
/// strokes holds about 7 MB; one of a 4096 px drawing can hold hundreds).
pub(super) const POOL_BYTES: usize = 256 << 20;

/// Objects kept for the next caller to refill, so an iteration does not take fresh memory
/// (and its page faults) from the kernel: the scheduler gives each job's pack back after
/// its batch, callers their expansion after the adjoint.
pub(super) struct Pool<T> {
    items: Mutex<Vec<T>>,
    /// Heap bytes an item holds.
    size: fn(&T) -> usize,
}

impl<T: Default> Pool<T> {
    pub(super) fn new(size: fn(&T) -> usize) -> Self {
        Pool {
            items: Mutex::new(Vec::new()),
            size,
        }
    }

    pub(super) fn take(&self) -> T {
        self.items
            .lock()
            .ok()
            .and_then(|mut v| v.pop())
            .unwrap_or_default()
    }

    /// Keeps `t` unless the pool is full (by count or bytes); otherwise drops it.
    pub(super) fn give(&self, t: T) {
        if let Ok(mut v) = self.items.lock() {
            let held: usize = v.iter().map(self.size).sum();
            if v.len() < POOL_MAX && held + (self.size)(&t) <= POOL_BYTES {
                v.push(t);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pool_keeps_what_its_count_and_bytes_allow() {
        let pool: Pool<Vec<u8>> = Pool::new(Vec::capacity);
        for _ in 0..POOL_MAX + 3 {
            pool.give(Vec::with_capacity(8));
        }
        assert_eq!(pool.items.lock().unwrap().len(), POOL_MAX);
        assert_eq!(pool.take().capacity(), 8, "a kept one is handed out");
        // Over the byte budget: dropped, not kept.
        pool.give(Vec::with_capacity(POOL_BYTES));
        assert!(pool.items.lock().unwrap().iter().all(|v| v.capacity() == 8));
        let empty: Pool<Vec<u8>> = Pool::new(Vec::capacity);
        assert_eq!(empty.take().capacity(), 0, "an empty pool makes a new one");
    }
}
