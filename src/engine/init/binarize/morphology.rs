//! Square-window filters on row-major grids, and the closing and hole filling of a mask.
//!
//! Owns [`max_filter`] (the local peak darkness, the max filter of the paper blocks),
//! [`dilate`], the morphological closing [`close`] and [`fill_holes`].
//!
//! Algorithm: the square filters are separable van Herk / Gil-Werman block prefix and suffix
//! scans, O(n) for any radius; the closing is a dilation and an erosion (the dilation of the
//! complement) on a grid padded by the radius, so ink at the border is kept; holes are the
//! 4-connected background components that do not touch the border, found by a depth-first
//! flood.
//!
//! Limits: square structuring elements only (a closing of radius r bridges gaps up to 2r px
//! in every direction, diagonals included).

use crate::engine::init::Mask;

/// Max over the square window of radius `r` (clamped to the grid), separable, O(n).
pub(super) fn max_filter(src: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    square_filter(src, w, h, r, f32::max)
}

/// Dilation by the square of radius `r` (outside the grid is background), separable, O(n).
pub(super) fn dilate(src: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    square_filter(src, w, h, r, |a, b| a | b)
}

/// `op` (associative, commutative, idempotent: max, or) over the square window of radius `r`
/// around every cell of the row-major `w × h` grid `src`, clipped to the grid. Separable, with
/// the van Herk / Gil-Werman block prefix and suffix scans over blocks of `2r + 1` (see
/// [`Span`] for windows clipped by the border): O(n) for any `r`, and the vertical pass works
/// on whole rows (cache friendly).
fn square_filter<T: Copy>(src: &[T], w: usize, h: usize, r: usize, op: fn(T, T) -> T) -> Vec<T> {
    if src.is_empty() || w == 0 || h == 0 || r == 0 || src.len() != w * h {
        return src.to_vec();
    }
    // Horizontal pass, row by row.
    let rx = r.min(w);
    let mut tmp = src.to_vec();
    let mut pre = src[..w].to_vec();
    let mut suf = src[..w].to_vec();
    for (row, out) in src.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        filter_line(row, rx, &mut pre, &mut suf, out, op);
    }
    // Vertical pass, on whole rows.
    let ry = r.min(h);
    let ky = 2 * ry + 1;
    let mut pre = tmp.clone();
    let mut suf = tmp.clone();
    for y in 1..h {
        if y % ky != 0 {
            let (done, cur) = pre.split_at_mut(y * w);
            for (c, &p) in cur[..w].iter_mut().zip(&done[(y - 1) * w..]) {
                *c = op(p, *c);
            }
        }
    }
    for y in (0..h.saturating_sub(1)).rev() {
        if (y + 1) % ky != 0 {
            let (cur, done) = suf.split_at_mut((y + 1) * w);
            for (c, &s) in cur[y * w..].iter_mut().zip(&done[..w]) {
                *c = op(s, *c);
            }
        }
    }
    let mut dst = tmp;
    for (y, out) in dst.chunks_exact_mut(w).enumerate() {
        let (a, b) = window(y, ry, h);
        if a + 2 * ry == b {
            // A full window: always across two blocks (or one block twice).
            let s_row = &suf[a * w..(a + 1) * w];
            let p_row = &pre[b * w..(b + 1) * w];
            for ((o, &s), &p) in out.iter_mut().zip(s_row).zip(p_row) {
                *o = op(s, p);
            }
            continue;
        }
        let s_row = &suf[a * w..(a + 1) * w];
        let p_row = &pre[b * w..(b + 1) * w];
        match split(a, b, ky) {
            Span::Prefix => out.copy_from_slice(p_row),
            Span::Suffix => out.copy_from_slice(s_row),
            Span::Both => {
                for ((o, &s), &p) in out.iter_mut().zip(s_row).zip(p_row) {
                    *o = op(s, p);
                }
            }
        }
    }
    dst
}

/// One line of [`square_filter`]: `out[i] = op(row[i - r ..= i + r])` (clipped), with the
/// block prefix and suffix scans in `pre` and `suf` (scratch, as long as `row`).
fn filter_line<T: Copy>(
    row: &[T],
    r: usize,
    pre: &mut [T],
    suf: &mut [T],
    out: &mut [T],
    op: fn(T, T) -> T,
) {
    let n = row.len();
    let k = 2 * r + 1;
    for ((src, p), s) in row.chunks(k).zip(pre.chunks_mut(k)).zip(suf.chunks_mut(k)) {
        let mut acc = src[0];
        for (pi, &v) in p.iter_mut().zip(src) {
            acc = op(acc, v);
            *pi = acc;
        }
        let mut acc = src[src.len() - 1];
        for (si, &v) in s.iter_mut().zip(src).rev() {
            acc = op(acc, v);
            *si = acc;
        }
    }
    // Full windows: suffix at the start, prefix at the end.
    if n > 2 * r {
        for ((o, &s), &p) in out[r..n - r]
            .iter_mut()
            .zip(&suf[..n - 2 * r])
            .zip(&pre[2 * r..])
        {
            *o = op(s, p);
        }
    }
    // Windows clipped by the ends.
    for i in (0..r.min(n)).chain(r.max(n.saturating_sub(r))..n) {
        let (a, b) = window(i, r, n);
        out[i] = match split(a, b, k) {
            Span::Prefix => pre[b],
            Span::Suffix => suf[a],
            Span::Both => op(suf[a], pre[b]),
        };
    }
}

/// The window `[i - r, i + r]` clipped to `[0, n - 1]`.
fn window(i: usize, r: usize, n: usize) -> (usize, usize) {
    (i.saturating_sub(r), i.saturating_add(r).min(n - 1))
}

/// How a window `[a, b]` (at most `k` long) is covered by the block scans of [`square_filter`].
enum Span {
    /// Inside one block, from its start: the prefix scan at `b`.
    Prefix,
    /// Inside one block, up to its end (or the line's end): the suffix scan at `a`.
    Suffix,
    /// Across two consecutive blocks: suffix at `a` and prefix at `b`.
    Both,
}

fn split(a: usize, b: usize, k: usize) -> Span {
    if a / k != b / k {
        Span::Both
    } else if a.is_multiple_of(k) {
        Span::Prefix
    } else {
        Span::Suffix
    }
}

/// Morphological closing by the square of radius `r`, computed on a grid padded by `r` so that
/// ink at the border is kept (the result contains the input).
pub(super) fn close(mask: &mut Mask, r: usize) {
    let (w, h) = (mask.width as usize, mask.height as usize);
    if r == 0 || w == 0 || h == 0 {
        return;
    }
    let r = r.min(w.max(h));
    let (pw, ph) = (w + 2 * r, h + 2 * r);
    let mut padded = vec![false; pw * ph];
    for y in 0..h {
        padded[(y + r) * pw + r..(y + r) * pw + r + w]
            .copy_from_slice(&mask.data[y * w..(y + 1) * w]);
    }
    let dilated = dilate(&padded, pw, ph, r);
    let complement: Vec<bool> = dilated.iter().map(|&v| !v).collect();
    let eroded_complement = dilate(&complement, pw, ph, r);
    for y in 0..h {
        for x in 0..w {
            mask.data[y * w + x] = !eroded_complement[(y + r) * pw + x + r];
        }
    }
}

/// Fills the background components (4-connected) that do not touch the border and have at
/// most `max_area` pixels. A depth-first flood whose stack holds only the frontier; the pixels
/// of a component are listed only while it is small enough to be a hole.
pub(super) fn fill_holes(mask: &mut Mask, max_area: usize) {
    let (w, h) = (mask.width as usize, mask.height as usize);
    if max_area == 0 || w == 0 || h == 0 {
        return;
    }
    let mut seen = vec![false; w * h];
    let mut stack: Vec<(u32, u32)> = Vec::new();
    let mut small: Vec<usize> = Vec::new();
    for sy in 0..h {
        for sx in 0..w {
            let start = sy * w + sx;
            if mask.data[start] || seen[start] {
                continue;
            }
            small.clear();
            let mut area = 0usize;
            let mut touches_border = false;
            seen[start] = true;
            stack.push((sx as u32, sy as u32));
            while let Some((x, y)) = stack.pop() {
                let (x, y) = (x as usize, y as usize);
                let i = y * w + x;
                area += 1;
                if area <= max_area {
                    small.push(i);
                }
                touches_border |= x == 0 || y == 0 || x == w - 1 || y == h - 1;
                let mut visit = |j: usize, nx: usize, ny: usize| {
                    if !mask.data[j] && !seen[j] {
                        seen[j] = true;
                        stack.push((nx as u32, ny as u32));
                    }
                };
                if x > 0 {
                    visit(i - 1, x - 1, y);
                }
                if x + 1 < w {
                    visit(i + 1, x + 1, y);
                }
                if y > 0 {
                    visit(i - w, x, y - 1);
                }
                if y + 1 < h {
                    visit(i + w, x, y + 1);
                }
            }
            if !touches_border && area <= max_area {
                for &i in &small {
                    mask.data[i] = true;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::init::binarize::test_images::*;
    use crate::engine::init::test_rng::Rng;

    #[test]
    fn square_filter_matches_naive() {
        let mut rng = Rng::new(11);
        for &(w, h) in &[(1usize, 1usize), (1, 9), (9, 1), (7, 5), (23, 17), (40, 3)] {
            let src: Vec<f32> = (0..w * h).map(|_| rng.unit() as f32).collect();
            let bits: Vec<bool> = src.iter().map(|&v| v < 0.1).collect();
            for r in [0usize, 1, 2, 3, 5, 8, 30, usize::MAX / 4] {
                let fast = max_filter(&src, w, h, r);
                let fast_bits = dilate(&bits, w, h, r);
                for y in 0..h {
                    for x in 0..w {
                        let (mut m, mut b) = (f32::NEG_INFINITY, false);
                        for yy in y.saturating_sub(r)..=y.saturating_add(r).min(h - 1) {
                            for xx in x.saturating_sub(r)..=x.saturating_add(r).min(w - 1) {
                                m = m.max(src[yy * w + xx]);
                                b |= bits[yy * w + xx];
                            }
                        }
                        assert_eq!(fast[y * w + x], m, "{w}x{h} r {r} at ({x}, {y})");
                        assert_eq!(fast_bits[y * w + x], b, "{w}x{h} r {r} at ({x}, {y})");
                    }
                }
            }
        }
    }

    #[test]
    fn dry_brush_line_is_solid() {
        for seed in 0..4 {
            let mut rng = Rng::new(100 + seed);
            let mut img = canvas(160, 64, 1.0);
            let cy = 30.4;
            draw_segment(&mut img, (10.0, cy), (150.0, cy), 5.0, 0.0);
            let mut lightened = 0;
            for v in img.data.iter_mut() {
                if *v < 1.0 && rng.unit() < 0.15 {
                    *v = 1.0;
                    lightened += 1;
                }
            }
            assert!(lightened > 50);
            let m = pipeline(&img);
            assert_eq!(count_holes(&m), 0, "seed {seed}");
            assert_eq!(count_components(&m), 1, "seed {seed}");
            for x in 15..145 {
                let (runs, total) = column_profile(&m, x);
                assert_eq!(runs, 1, "seed {seed} column {x}");
                assert!((3..=7).contains(&total), "seed {seed} column {x}: {total}");
                for y in 29..=31 {
                    assert!(m.get(x, y), "seed {seed} core ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn dry_brush_on_tinted_grainy_paper_is_solid() {
        let mut rng = Rng::new(77);
        let mut img = canvas(160, 64, 0.85);
        draw_segment(&mut img, (10.0, 30.4), (150.0, 30.4), 5.0, 0.15);
        for v in img.data.iter_mut() {
            if *v < 0.85 && rng.unit() < 0.15 {
                *v = 0.85;
            }
        }
        add_grain(&mut img, 0.05, &mut rng);
        let m = pipeline(&img);
        assert_eq!(count_holes(&m), 0);
        assert_eq!(count_components(&m), 1);
        for x in 15..145 {
            let (runs, total) = column_profile(&m, x);
            assert_eq!(runs, 1, "column {x}");
            assert!((3..=7).contains(&total), "column {x}: {total}");
        }
    }
}
