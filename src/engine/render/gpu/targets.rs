//! Targets kept on the device across iterations: the bookkeeping of one device buffer that
//! holds the target images of recent jobs, so a fit uploads its target once, not every
//! iteration (1 MB per iteration at 512 px).
//!
//! A target is found again by content: each [`super::pack::JobPack`] carries a
//! [`SharedTarget`], the target's bytes behind an `Arc` with a 64-bit hash of them (computed
//! on the caller's thread, once per fit: [`SharedTarget::reuse`]), and a hit is confirmed by
//! comparing the bytes with those kept here, so two targets whose hashes collide are never
//! confused. A fit's packs share one `Arc`, which is also what the cache keeps, so its
//! iterations neither copy nor hash nor compare the target (the pointers are equal); only
//! [`SharedTarget::reuse`] compares the caller's image with the one it shared last (one
//! `memcmp`: the image may have changed in place).
//! Placement is first fit. A target that does not fit first evicts the least recently used
//! targets that the batch does not read, down to `keep` elements; then the buffer grows (to a
//! power of two, within the device limit; the device copies the old contents over); then more
//! targets the batch does not read are evicted. Where that is still not enough (the buffer is
//! at the limit and full of the batch's own targets, or too fragmented), the cache starts
//! over: every target of the batch is placed from offset 0 and uploaded again. Limits: each
//! resident target is kept on the CPU too (the byte comparison needs it; it is the `Arc` the
//! packs share, not a copy).

use std::sync::Arc;

/// [`super::layout::GpuJob::target_offset`] of a job without a target (a forward-only render).
pub use super::layout::NO_TARGET;

/// Target elements kept resident by default (64 MiB of f32: 64 targets of 512 × 512).
pub const DEFAULT_KEEP: usize = 16 << 20;

/// A target image as the packs of a fit share it: its bytes once in memory and their hash.
#[derive(Clone)]
pub struct SharedTarget {
    key: u64,
    data: Arc<[f32]>,
}

impl SharedTarget {
    /// A copy of `data` with its hash (rustc-hash's FxHasher: fast, not collision-proof; a
    /// hit is confirmed by comparing the bytes).
    pub fn new(data: &[f32]) -> Self {
        use std::hash::Hasher;
        let mut h = rustc_hash::FxHasher::default();
        h.write_usize(data.len());
        h.write(bytemuck::cast_slice(data));
        SharedTarget {
            key: h.finish(),
            data: data.into(),
        }
    }

    /// The target `memo` holds where its bytes are those of `data`, else a new one, which
    /// `memo` then holds: a fit that passes the same image every iteration shares one copy
    /// and hashes it once.
    pub fn reuse(memo: &mut Option<SharedTarget>, data: &[f32]) -> SharedTarget {
        match memo {
            Some(t) if same(&t.data, data) => t.clone(),
            _ => memo.insert(SharedTarget::new(data)).clone(),
        }
    }

    pub fn key(&self) -> u64 {
        self.key
    }

    pub fn data(&self) -> &[f32] {
        &self.data
    }
}

/// The same bytes: the same `Arc`, or a hash match confirmed byte for byte.
impl PartialEq for SharedTarget {
    fn eq(&self, other: &Self) -> bool {
        self.key == other.key
            && (Arc::ptr_eq(&self.data, &other.data) || same(&self.data, &other.data))
    }
}

/// The hash and the length (the bytes would fill a log).
impl std::fmt::Debug for SharedTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SharedTarget")
            .field("key", &format_args!("{:#018x}", self.key))
            .field("len", &self.data.len())
            .finish()
    }
}

struct Entry {
    target: SharedTarget,
    offset: usize,
    /// Tick of the last batch that read it.
    used: u64,
}

/// Where the targets of one batch are, and what must be uploaded first.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Placement {
    /// Per job: offset of its target in the buffer (elements), or [`NO_TARGET`].
    pub offsets: Vec<u32>,
    /// (job, offset): the targets to upload before the batch runs.
    pub uploads: Vec<(usize, usize)>,
    /// Where the buffer must be replaced by a larger one before the uploads.
    pub grow: Option<Grow>,
}

/// A larger target buffer: its size, and how many elements of the old one to copy into it
/// first (0 where the cache started over).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Grow {
    pub to: usize,
    pub copy: usize,
}

/// The bookkeeping of the device's target buffer.
pub struct TargetCache {
    entries: Vec<Entry>,
    /// Size of the device buffer, elements (0: none yet).
    cap: usize,
    keep: usize,
    tick: u64,
}

fn same(a: &[f32], b: &[f32]) -> bool {
    bytemuck::cast_slice::<f32, u8>(a) == bytemuck::cast_slice::<f32, u8>(b)
}

impl TargetCache {
    /// An empty cache that keeps up to `keep` elements of targets no batch reads.
    pub fn new(keep: usize) -> Self {
        TargetCache {
            entries: Vec::new(),
            cap: 0,
            keep,
            tick: 0,
        }
    }

    /// Size of the device buffer the placements assume, elements.
    pub fn capacity(&self) -> usize {
        self.cap
    }

    /// Elements of resident targets.
    pub fn resident(&self) -> usize {
        self.entries.iter().map(|e| e.target.data.len()).sum()
    }

    /// Forgets every target (after a failed batch: what its uploads left is unknown). The
    /// buffer stays.
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// Places the targets of one batch (`None`: a job without one); `limit` is the largest
    /// buffer the device allows, elements, and must hold the batch's distinct targets
    /// together (the batch's pixels fit it).
    pub fn place(&mut self, targets: &[Option<&SharedTarget>], limit: usize) -> Placement {
        self.tick += 1;
        let old_cap = self.cap;
        let mut p = self.place_in(targets, limit);
        if self.cap != old_cap {
            p.placement.grow = Some(Grow {
                to: self.cap,
                copy: if p.started_over { 0 } else { old_cap },
            });
        }
        p.placement
    }

    fn place_in(&mut self, targets: &[Option<&SharedTarget>], limit: usize) -> Placed {
        let mut p = Placement {
            offsets: vec![NO_TARGET; targets.len()],
            ..Placement::default()
        };
        // Jobs whose target is not resident: the first of each distinct target, then the
        // jobs that share one of those.
        let mut missing: Vec<usize> = Vec::new();
        let mut alias: Vec<(usize, usize)> = Vec::new();
        // The byte comparisons (1 MB per job at 512 px) run on the scheduler thread, once per
        // job and batch: in parallel, since nothing below changes what they find.
        let found: Vec<Option<usize>> = {
            use rayon::prelude::*;
            let this = &*self;
            targets
                .par_iter()
                .map(|t| t.and_then(|t| this.find(t)))
                .collect()
        };
        for (j, t) in targets.iter().enumerate() {
            let Some(t) = *t else { continue };
            if let Some(i) = found[j] {
                let e = &mut self.entries[i];
                e.used = self.tick;
                p.offsets[j] = e.offset as u32;
            } else if let Some(&m) = missing
                .iter()
                .find(|&&m| targets[m].is_some_and(|o| o == t))
            {
                alias.push((j, m));
            } else {
                missing.push(j);
            }
        }
        for &m in &missing {
            let Some(t) = targets[m] else {
                continue;
            };
            match self.make_room(t.data.len(), limit) {
                Some(offset) => {
                    self.insert(t, offset);
                    p.offsets[m] = offset as u32;
                    p.uploads.push((m, offset));
                }
                None => {
                    return Placed {
                        placement: self.start_over(targets, limit),
                        started_over: true,
                    }
                }
            }
        }
        for (j, m) in alias {
            p.offsets[j] = p.offsets[m];
        }
        Placed {
            placement: p,
            started_over: false,
        }
    }

    /// An offset for `len` elements: evicts least recently used targets the current batch
    /// does not read down to `keep`, then grows the buffer (within `limit`), then evicts
    /// more until a gap fits.
    fn make_room(&mut self, len: usize, limit: usize) -> Option<usize> {
        while self.resident() + len > self.keep && self.evict_one() {}
        loop {
            if let Some(off) = self.gap(len) {
                return Some(off);
            }
            if self.cap < limit {
                let end = self
                    .entries
                    .iter()
                    .map(|e| e.offset + e.target.data.len())
                    .max()
                    .unwrap_or(0);
                self.cap = (end + len).next_power_of_two().max(2 * self.cap).min(limit);
                continue;
            }
            if !self.evict_one() {
                return None;
            }
        }
    }

    /// First gap of `len` elements within the capacity.
    fn gap(&self, len: usize) -> Option<usize> {
        let mut at = 0;
        for (start, end) in self.spans() {
            if start - at >= len {
                return Some(at);
            }
            at = end;
        }
        (self.cap.saturating_sub(at) >= len).then_some(at)
    }

    /// The resident targets' element ranges, in buffer order.
    fn spans(&self) -> Vec<(usize, usize)> {
        let mut spans: Vec<(usize, usize)> = self
            .entries
            .iter()
            .map(|e| (e.offset, e.offset + e.target.data.len()))
            .collect();
        spans.sort_unstable();
        spans
    }

    /// Evicts the least recently used target not read by the current batch.
    fn evict_one(&mut self) -> bool {
        let old = self
            .entries
            .iter()
            .enumerate()
            .filter(|(_, e)| e.used < self.tick)
            .min_by_key(|(_, e)| e.used)
            .map(|(i, _)| i);
        match old {
            Some(i) => {
                self.entries.swap_remove(i);
                true
            }
            None => false,
        }
    }

    /// The resident entry holding these bytes (the same `Arc`, or a hash match confirmed
    /// byte for byte).
    fn find(&self, t: &SharedTarget) -> Option<usize> {
        self.entries.iter().position(|e| e.target == *t)
    }

    fn insert(&mut self, t: &SharedTarget, offset: usize) {
        self.entries.push(Entry {
            target: t.clone(),
            offset,
            used: self.tick,
        });
    }

    /// Forgets everything and places the batch's distinct targets from offset 0, growing
    /// the buffer (to a power of two, within `limit`) where they do not fit.
    fn start_over(&mut self, targets: &[Option<&SharedTarget>], limit: usize) -> Placement {
        self.entries.clear();
        let mut p = Placement {
            offsets: vec![NO_TARGET; targets.len()],
            ..Placement::default()
        };
        let mut at = 0;
        for (j, t) in targets.iter().enumerate() {
            let Some(t) = *t else { continue };
            if let Some(i) = self.find(t) {
                p.offsets[j] = self.entries[i].offset as u32;
                continue;
            }
            self.insert(t, at);
            p.offsets[j] = at as u32;
            p.uploads.push((j, at));
            at += t.data.len();
        }
        if at > self.cap {
            self.cap = at.next_power_of_two().min(limit).max(at);
        }
        p
    }
}

struct Placed {
    placement: Placement,
    started_over: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMIT: usize = 1 << 20;

    /// A target of `n` elements of value `v` under the hash `key` (a chosen one, so the
    /// tests can make two targets collide).
    fn img(key: u64, v: f32, n: usize) -> SharedTarget {
        SharedTarget {
            key,
            data: vec![v; n].into(),
        }
    }

    /// Offsets of distinct resident targets never overlap and lie within the capacity.
    fn check_disjoint(c: &TargetCache) {
        let spans = c.spans();
        for w in spans.windows(2) {
            assert!(w[0].1 <= w[1].0, "overlap: {spans:?}");
        }
        if let Some(last) = spans.last() {
            assert!(last.1 <= c.cap, "{spans:?} beyond {}", c.cap);
        }
    }

    #[test]
    fn a_target_is_uploaded_once_then_found_again() {
        let mut c = TargetCache::new(DEFAULT_KEEP);
        let (a, b) = (img(1, 0.5, 100), img(2, 0.25, 100));
        let p = c.place(&[Some(&a), None, Some(&b)], LIMIT);
        assert_eq!(p.offsets, vec![0, NO_TARGET, 100]);
        assert_eq!(p.uploads, vec![(0, 0), (2, 100)]);
        assert_eq!(p.grow, Some(Grow { to: 256, copy: 0 }));
        let p = c.place(&[Some(&b), Some(&a)], LIMIT);
        assert_eq!(p.offsets, vec![100, 0]);
        assert!(p.uploads.is_empty() && p.grow.is_none());
        // Found by its bytes too, not only as the same `Arc`.
        let p = c.place(&[Some(&img(1, 0.5, 100))], LIMIT);
        assert_eq!(p.offsets, vec![0]);
        assert!(p.uploads.is_empty());
        check_disjoint(&c);
    }

    #[test]
    fn jobs_sharing_a_target_share_one_upload() {
        let mut c = TargetCache::new(DEFAULT_KEEP);
        let a = img(7, 0.5, 64);
        let p = c.place(&[Some(&a), Some(&img(7, 0.5, 64))], LIMIT);
        assert_eq!(p.offsets, vec![0, 0]);
        assert_eq!(p.uploads.len(), 1);
        // Again once resident, with a third, new target between them.
        let b = img(8, 0.1, 64);
        let p = c.place(&[Some(&a), Some(&b), Some(&b)], LIMIT);
        assert_eq!(p.offsets, vec![0, 64, 64]);
        assert_eq!(p.uploads, vec![(1, 64)]);
    }

    #[test]
    fn a_hash_collision_is_not_a_hit() {
        let mut c = TargetCache::new(DEFAULT_KEEP);
        let (a, b) = (img(42, 0.5, 32), img(42, 0.6, 32));
        c.place(&[Some(&a)], LIMIT);
        let p = c.place(&[Some(&b)], LIMIT);
        assert_eq!(
            p.uploads.len(),
            1,
            "same hash, other bytes: must be uploaded"
        );
        assert_ne!(p.offsets[0], 0, "and must not overwrite the other");
        // Within one batch too.
        let p = c.place(&[Some(&a), Some(&b), Some(&img(9, 0.5, 32))], LIMIT);
        assert!(p.uploads.len() == 1 && p.uploads[0].0 == 2);
        assert_ne!(p.offsets[0], p.offsets[1]);
        check_disjoint(&c);
    }

    #[test]
    fn a_fit_shares_one_copy_and_a_changed_image_is_noticed() {
        let mut memo = None;
        let mut image = vec![0.25f32; 50];
        let first = SharedTarget::reuse(&mut memo, &image);
        assert_eq!(first, SharedTarget::new(&image), "the hash is the bytes'");
        let again = SharedTarget::reuse(&mut memo, &image.clone());
        assert!(
            Arc::ptr_eq(&first.data, &again.data),
            "the same bytes: one copy"
        );
        // The caller changed its image in place: a new copy, a new hash.
        image[7] = 0.75;
        let changed = SharedTarget::reuse(&mut memo, &image);
        assert_eq!(changed.data(), &image[..]);
        assert_ne!(changed.key(), first.key());
        assert!(!Arc::ptr_eq(&first.data, &changed.data));
        assert_ne!(changed, first);
        // And the cache does not take it for the first.
        let mut c = TargetCache::new(DEFAULT_KEEP);
        c.place(&[Some(&first)], LIMIT);
        assert_eq!(c.place(&[Some(&changed)], LIMIT).uploads.len(), 1);
    }

    #[test]
    fn the_buffer_grows_keeping_what_it_holds() {
        let mut c = TargetCache::new(DEFAULT_KEEP);
        let imgs: Vec<SharedTarget> = (0..5).map(|i| img(i, i as f32, 100)).collect();
        let all = |n: usize| -> Vec<Option<&SharedTarget>> { imgs[..n].iter().map(Some).collect() };
        let limit = 500;
        assert_eq!(
            c.place(&all(2), limit).grow,
            Some(Grow { to: 256, copy: 0 })
        );
        let p = c.place(&all(3), limit);
        assert_eq!(
            p.grow,
            Some(Grow { to: 500, copy: 256 }),
            "capped by the limit"
        );
        assert_eq!(p.uploads, vec![(2, 200)], "the others stay where they were");
        let p = c.place(&all(5), limit);
        assert_eq!(p.uploads, vec![(3, 300), (4, 400)]);
        assert!(p.grow.is_none());
        check_disjoint(&c);
    }

    #[test]
    fn least_recently_used_targets_are_evicted_down_to_keep() {
        let mut c = TargetCache::new(300);
        let imgs: Vec<SharedTarget> = (0..5).map(|i| img(i, i as f32, 100)).collect();
        for t in imgs.iter().take(3) {
            c.place(&[Some(t)], LIMIT);
        }
        assert_eq!(c.resident(), 300);
        // Target 0 read again: 1 is now the oldest.
        assert!(c.place(&[Some(&imgs[0])], LIMIT).uploads.is_empty());
        let p = c.place(&[Some(&imgs[3])], LIMIT);
        assert_eq!(p.uploads, vec![(0, 100)], "into 1's place");
        assert_eq!(c.resident(), 300);
        assert!(c.place(&[Some(&imgs[0])], LIMIT).uploads.is_empty());
        assert!(c.place(&[Some(&imgs[2])], LIMIT).uploads.is_empty());
        assert_eq!(c.place(&[Some(&imgs[1])], LIMIT).uploads.len(), 1);
        check_disjoint(&c);
    }

    #[test]
    fn the_batch_targets_are_never_evicted_and_fragmentation_starts_over() {
        let mut c = TargetCache::new(DEFAULT_KEEP);
        let (a, b, d) = (img(1, 1.0, 100), img(2, 2.0, 100), img(3, 3.0, 100));
        let f = img(4, 4.0, 150);
        let limit = 300;
        c.place(&[Some(&a), Some(&b), Some(&d)], limit);
        assert_eq!(c.capacity(), 300);
        // b stays; a and d go, but their gaps (100 each) cannot hold f (150): start over.
        let p = c.place(&[Some(&b), Some(&f)], limit);
        assert_eq!(p.offsets, vec![0, 100]);
        assert_eq!(p.uploads, vec![(0, 0), (1, 100)]);
        assert!(p.grow.is_none());
        assert_eq!(c.resident(), 250);
        check_disjoint(&c);
    }

    #[test]
    fn targets_of_other_sizes_fill_gaps_first_fit() {
        let mut c = TargetCache::new(200);
        let (a, b, d) = (img(1, 1.0, 100), img(2, 2.0, 100), img(3, 3.0, 50));
        c.place(&[Some(&a), Some(&b)], LIMIT);
        // Over keep: a (not read by this batch) goes; d takes its place.
        let p = c.place(&[Some(&d), Some(&b)], LIMIT);
        assert_eq!(p.offsets, vec![0, 100]);
        assert_eq!(c.resident(), 150);
        check_disjoint(&c);
    }
}
