//! One-pixel skeleton of a binary line-art mask (paper section 3.1, after Zhang and Suen 1984).
//!
//! Owns [`thin`], which turns the clean ink [`Mask`] into a one-pixel-wide, 8-connected
//! centre line that the skeleton graph (`super::graph`) is built on.
//!
//! Algorithm: Zhang–Suen thinning, two sub-iterations per pass until a pass deletes nothing;
//! pixels outside the image count as background. Each sub-iteration marks its candidates on
//! the image as it stood when the sub-iteration began (the paper's parallel rule), then
//! commits them one at a time in raster order, re-checking each on the current image, so a
//! 2x2 block cannot vanish; and a *tip* (a pixel whose only two neighbours touch) is deleted
//! only while both neighbours are well supported, so two-pixel-thick diagonals are not eaten
//! from their ends (the two known failures of plain Zhang–Suen, which erase a thick diagonal
//! stroke almost entirely). A clean-up pass then deletes, in raster order
//! until stable, every remaining *simple* pixel (its removal keeps its neighbours 8-connected
//! and opens no hole) that is not an end point: the "4-connected corner" staircase pixels.
//!
//! Guarantees: a subset of the input with the same number of 8-connected ink components and
//! 4-connected background components (a ring stays a ring, a blob becomes a pixel or a short
//! stub, never vanishes); one pixel wide in the sense that only end points (one neighbour,
//! or two neighbours that touch) and pixels whose removal would change the topology remain;
//! deterministic. Limits: the result is slightly raster-order biased (a diagonal step may sit
//! one pixel off centre); a square (or image-clipped) stroke end bends towards its
//! bottom-right corner over about half the stroke width, because Zhang–Suen's first
//! sub-iteration peels the south and east sides together; bumps on a thick outline give short
//! spurs, pruned later on the graph; a T-junction centre may move by a pixel where the
//! clean-up straightens a corner; a 3x3 dot becomes a three-pixel stub, not one pixel.

use super::Mask;

/// Offsets `(dx, dy)` of the eight neighbours P2..P9 of Zhang and Suen: N, NE, E, SE, S, SW,
/// W, NW (clockwise from north; y points down). Bit `k` of a neighbourhood code is the ink of
/// `NEIGHBOURS[k]`; 4-neighbours sit at even `k`.
pub(crate) const NEIGHBOURS: [(i64, i64); 8] = [
    (0, -1),
    (1, -1),
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
];

/// Fewest ink neighbours a Zhang–Suen deletion allows (fewer: an end point or isolated pixel).
const ZS_MIN_NEIGHBOURS: u32 = 2;
/// Ink neighbours of a *tip*: a pixel whose two neighbours touch (A(P1) = 1 forces that).
const TIP_NEIGHBOURS: u32 = 2;
/// Ink neighbours each neighbour of a tip needs for the tip to be deleted: a bump on a thick
/// boundary goes, the tip of a thin (two-pixel-thick diagonal) line stays. Plain Zhang–Suen
/// deletes every tip and so eats two-pixel-thick diagonal strokes from their ends.
const TIP_SUPPORT_NEIGHBOURS: u32 = 4;
/// Fewest ink neighbours a clean-up deletion needs (fewer: an end point or isolated pixel).
const CLEANUP_MIN_NEIGHBOURS: u32 = 2;
/// Most ink neighbours a Zhang–Suen deletion allows (more: an interior pixel).
const ZS_MAX_NEIGHBOURS: u32 = 6;
/// Background-to-ink transitions around the ring that a Zhang–Suen deletion requires.
const ZS_TRANSITIONS: u32 = 1;

/// Bits of the neighbourhood code for P2 (N), P4 (E), P6 (S) and P8 (W).
const BIT_N: u8 = 1 << 0;
const BIT_E: u8 = 1 << 2;
const BIT_S: u8 = 1 << 4;
const BIT_W: u8 = 1 << 6;

/// Thins `mask` to a one-pixel-wide, 8-connected skeleton with the same topology.
///
/// Zhang–Suen thinning (with topology-safe sequential commits and supported-tip deletion)
/// followed by removal of the redundant staircase pixels; see the module docs. The result has
/// the same size as `mask` and is a subset of it. Any mask is accepted (empty, 1x1, all ink,
/// ink on the borders); pixels outside the image count as background.
pub fn thin(mask: &Mask) -> Mask {
    let mut out = mask.clone();
    // Guard against a malformed mask whose buffer disagrees with its size.
    if out.data.len() != out.width as usize * out.height as usize {
        out.data
            .resize(out.width as usize * out.height as usize, false);
    }
    if out.width == 0 || out.height == 0 {
        return out;
    }
    let mut ink: Vec<(i64, i64)> = ink_pixels(&out);

    // Zhang–Suen: passes of two sub-iterations until a whole pass deletes nothing.
    loop {
        let mut changed = false;
        for first_step in [true, false] {
            let candidates: Vec<(i64, i64)> = ink
                .iter()
                .copied()
                .filter(|&(x, y)| zs_deletable(&out, x, y, first_step))
                .collect();
            for (x, y) in candidates {
                // Re-check on the current image: earlier commits of this sub-iteration may
                // have made the pixel an end point, a bridge or an unsupported tip.
                if zs_deletable(&out, x, y, first_step) {
                    out.set(x, y, false);
                    changed = true;
                }
            }
            ink.retain(|&(x, y)| out.get(x, y));
        }
        if !changed {
            break;
        }
    }

    // Clean-up: delete simple non-end pixels (staircase corners) until stable.
    loop {
        let mut changed = false;
        for &(x, y) in &ink {
            if !out.get(x, y) {
                continue;
            }
            let code = neighbourhood(&out, x, y);
            if !is_end_point(code) && code.count_ones() >= CLEANUP_MIN_NEIGHBOURS && is_simple(code)
            {
                out.set(x, y, false);
                changed = true;
            }
        }
        ink.retain(|&(x, y)| out.get(x, y));
        if !changed {
            break;
        }
    }
    out
}

/// Ink pixels of `mask` in raster order.
fn ink_pixels(mask: &Mask) -> Vec<(i64, i64)> {
    let w = mask.width as usize;
    mask.data
        .iter()
        .enumerate()
        .filter(|&(_, &v)| v)
        .map(|(i, _)| ((i % w) as i64, (i / w) as i64))
        .collect()
}

/// Neighbourhood code of (x, y): bit `k` set when `NEIGHBOURS[k]` is ink.
pub(crate) fn neighbourhood(mask: &Mask, x: i64, y: i64) -> u8 {
    NEIGHBOURS
        .iter()
        .enumerate()
        .fold(0u8, |code, (k, &(dx, dy))| {
            if mask.get(x + dx, y + dy) {
                code | (1 << k)
            } else {
                code
            }
        })
}

/// Zhang and Suen's A(P1): background→ink transitions in the cyclic sequence P2, P3, …, P9, P2.
fn transitions(code: u8) -> u32 {
    (code.rotate_right(1) & !code).count_ones()
}

/// The part of the Zhang–Suen test that guards topology: 2 ≤ B(P1) ≤ 6 and A(P1) = 1.
fn zs_topology_ok(code: u8) -> bool {
    let b = code.count_ones();
    (ZS_MIN_NEIGHBOURS..=ZS_MAX_NEIGHBOURS).contains(&b) && transitions(code) == ZS_TRANSITIONS
}

/// The deletion test of the thinning phase at (x, y): Zhang–Suen's, except that a tip is
/// only deleted while both its neighbours are well supported (`TIP_SUPPORT_NEIGHBOURS`).
fn zs_deletable(mask: &Mask, x: i64, y: i64, first_step: bool) -> bool {
    let code = neighbourhood(mask, x, y);
    if !zs_candidate(code, first_step) {
        return false;
    }
    code.count_ones() != TIP_NEIGHBOURS
        || NEIGHBOURS.iter().enumerate().all(|(k, &(dx, dy))| {
            code & (1 << k) == 0
                || neighbourhood(mask, x + dx, y + dy).count_ones() >= TIP_SUPPORT_NEIGHBOURS
        })
}

/// The full Zhang–Suen deletion test for sub-iteration 1 (`first_step`) or 2.
fn zs_candidate(code: u8, first_step: bool) -> bool {
    let has = |bit: u8| code & bit != 0;
    let (n, e, s, w) = (has(BIT_N), has(BIT_E), has(BIT_S), has(BIT_W));
    // Step 1: P2·P4·P6 = 0 and P4·P6·P8 = 0; step 2: P2·P4·P8 = 0 and P2·P6·P8 = 0.
    let directional = if first_step {
        !(e && s && (n || w))
    } else {
        !(n && w && (e || s))
    };
    directional && zs_topology_ok(code)
}

/// An end point of the clean-up: one ink neighbour, or two that touch each other along an
/// edge (consecutive in the ring), as at the tip of a diagonal staircase.
fn is_end_point(code: u8) -> bool {
    match code.count_ones() {
        1 => true,
        2 => code & code.rotate_right(1) != 0,
        _ => false,
    }
}

/// Whether deleting the centre keeps the topology (8-connected ink, 4-connected background):
/// Yokoi's 8-connectivity number, Σ over the 4-neighbours k of x̄ₖ − x̄ₖ·x̄ₖ₊₁·x̄ₖ₊₂ with
/// x̄ = 1 − x, equals 1.
pub(crate) fn is_simple(code: u8) -> bool {
    let bg = |k: usize| u32::from(code & (1 << (k % 8)) == 0);
    let c8: u32 = (0..8)
        .step_by(2)
        .map(|k| bg(k) - bg(k) * bg(k + 1) * bg(k + 2))
        .sum();
    c8 == 1
}

#[cfg(test)]
pub(crate) mod test_support {
    //! Shape drawing and topology helpers shared by the skeleton and graph tests.

    use super::super::Mask;
    use std::collections::VecDeque;

    /// Sets every pixel whose centre is within `radius` of the segment `p0`–`p1`.
    pub fn draw_segment(mask: &mut Mask, p0: (f64, f64), p1: (f64, f64), radius: f64) {
        let (dx, dy) = (p1.0 - p0.0, p1.1 - p0.1);
        let len2 = dx * dx + dy * dy;
        for y in 0..mask.height as i64 {
            for x in 0..mask.width as i64 {
                let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
                let t = if len2 > 0.0 {
                    (((cx - p0.0) * dx + (cy - p0.1) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (qx, qy) = (p0.0 + t * dx, p0.1 + t * dy);
                if (cx - qx).powi(2) + (cy - qy).powi(2) <= radius * radius {
                    mask.set(x, y, true);
                }
            }
        }
    }

    /// Sets the axis-aligned rectangle `[x0, x1) x [y0, y1)`.
    pub fn draw_rect(mask: &mut Mask, x0: i64, y0: i64, x1: i64, y1: i64) {
        for y in y0..y1 {
            for x in x0..x1 {
                mask.set(x, y, true);
            }
        }
    }

    /// Sets every pixel whose centre lies at a distance in `[r_in, r_out]` from `c`.
    pub fn draw_ring(mask: &mut Mask, c: (f64, f64), r_in: f64, r_out: f64) {
        for y in 0..mask.height as i64 {
            for x in 0..mask.width as i64 {
                let d = ((x as f64 + 0.5 - c.0).powi(2) + (y as f64 + 0.5 - c.1).powi(2)).sqrt();
                if d >= r_in && d <= r_out {
                    mask.set(x, y, true);
                }
            }
        }
    }

    /// Number of connected components of pixels equal to `value` (8-connected for ink,
    /// 4-connected for background; the outside of the image counts as one background
    /// component touching every border background pixel).
    pub fn components(mask: &Mask, value: bool) -> usize {
        let (w, h) = (mask.width as i64 + 2, mask.height as i64 + 2);
        // Pad by one pixel of background so the outside is one component.
        let at = |x: i64, y: i64| mask.get(x - 1, y - 1) == value;
        let mut seen = vec![false; (w * h) as usize];
        let offsets: &[(i64, i64)] = if value {
            &[
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ]
        } else {
            &[(1, 0), (-1, 0), (0, 1), (0, -1)]
        };
        let mut count = 0;
        for y in 0..h {
            for x in 0..w {
                if seen[(y * w + x) as usize] || !at(x, y) {
                    continue;
                }
                count += 1;
                seen[(y * w + x) as usize] = true;
                let mut queue = VecDeque::from([(x, y)]);
                while let Some((px, py)) = queue.pop_front() {
                    for &(dx, dy) in offsets {
                        let (qx, qy) = (px + dx, py + dy);
                        if qx < 0 || qy < 0 || qx >= w || qy >= h {
                            continue;
                        }
                        let i = (qy * w + qx) as usize;
                        if !seen[i] && at(qx, qy) {
                            seen[i] = true;
                            queue.push_back((qx, qy));
                        }
                    }
                }
            }
        }
        count
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::*;
    use super::*;

    /// Reference simple-point test: the ink neighbours form one 8-component and the
    /// background neighbours that touch the centre along an edge form one 4-component.
    fn simple_by_definition(code: u8) -> bool {
        let ink = |k: usize| code & (1 << (k % 8)) != 0;
        // Ink components on the ring, 8-adjacency: ring neighbours k, k+1 are always adjacent;
        // additionally 4-neighbours k and k+2 are adjacent (they touch at a corner).
        fn find(p: &[usize], i: usize) -> usize {
            let mut i = i;
            while p[i] != i {
                i = p[i];
            }
            i
        }
        fn union(p: &mut [usize], a: usize, b: usize) {
            let (ra, rb) = (find(p, a), find(p, b));
            p[ra] = rb;
        }
        let mut parent: Vec<usize> = (0..8).collect();
        for k in 0..8 {
            if ink(k) && ink(k + 1) {
                union(&mut parent, k, (k + 1) % 8);
            }
            if k % 2 == 0 && ink(k) && ink(k + 2) {
                union(&mut parent, k, (k + 2) % 8);
            }
        }
        let mut ink_roots: Vec<usize> = (0..8)
            .filter(|&k| ink(k))
            .map(|k| find(&parent, k))
            .collect();
        ink_roots.sort();
        ink_roots.dedup();
        // Background components, 4-adjacency on the ring: consecutive ring pixels.
        let mut bparent: Vec<usize> = (0..8).collect();
        for k in 0..8 {
            if !ink(k) && !ink(k + 1) {
                union(&mut bparent, k, (k + 1) % 8);
            }
        }
        let mut bg_roots: Vec<usize> = (0..8)
            .step_by(2)
            .filter(|&k| !ink(k))
            .map(|k| find(&bparent, k))
            .collect();
        bg_roots.sort();
        bg_roots.dedup();
        ink_roots.len() == 1 && bg_roots.len() == 1
    }

    #[test]
    fn yokoi_number_matches_the_definition_of_a_simple_pixel() {
        for code in 0..=255u8 {
            assert_eq!(
                is_simple(code),
                simple_by_definition(code),
                "code {code:08b}"
            );
        }
    }

    #[test]
    fn zhang_suen_topology_test_implies_simple() {
        for code in 0..=255u8 {
            if zs_topology_ok(code) {
                assert!(is_simple(code), "code {code:08b}");
            }
        }
    }

    /// No pixel of a thinned mask can be deleted by the clean-up rule, and no 2x2 block is ink.
    fn assert_thin(m: &Mask) {
        for y in 0..m.height as i64 {
            for x in 0..m.width as i64 {
                if !m.get(x, y) {
                    continue;
                }
                let code = neighbourhood(m, x, y);
                assert!(
                    is_end_point(code) || code.count_ones() < 2 || !is_simple(code),
                    "deletable pixel ({x}, {y}) left"
                );
                assert!(
                    !(m.get(x + 1, y) && m.get(x, y + 1) && m.get(x + 1, y + 1)),
                    "2x2 block at ({x}, {y})"
                );
            }
        }
    }

    fn assert_same_topology(a: &Mask, b: &Mask) {
        assert_eq!(components(a, true), components(b, true), "ink components");
        assert_eq!(
            components(a, false),
            components(b, false),
            "background components"
        );
    }

    fn assert_subset(thin: &Mask, of: &Mask) {
        assert!(thin.data.iter().zip(&of.data).all(|(&t, &o)| !t || o));
    }

    fn check(m: &Mask) -> Mask {
        let t = thin(m);
        assert_eq!((t.width, t.height), (m.width, m.height));
        assert_subset(&t, m);
        assert_same_topology(&t, m);
        assert_thin(&t);
        t
    }

    #[test]
    fn empty_and_tiny_masks() {
        for (w, h) in [(0, 0), (0, 5), (5, 0), (1, 1), (3, 1), (1, 3)] {
            let m = Mask::new(w, h);
            assert_eq!(thin(&m), m);
        }
        let mut one = Mask::new(1, 1);
        one.set(0, 0, true);
        assert_eq!(thin(&one), one);
        // A malformed buffer is tolerated.
        let bad = Mask {
            width: 3,
            height: 3,
            data: vec![true; 4],
        };
        let _ = thin(&bad);
    }

    #[test]
    fn all_ink_masks_keep_one_component() {
        for (w, h) in [
            (1, 1),
            (2, 2),
            (3, 3),
            (7, 3),
            (10, 7),
            (16, 16),
            (1, 9),
            (9, 1),
        ] {
            let m = Mask {
                width: w,
                height: h,
                data: vec![true; (w * h) as usize],
            };
            let t = check(&m);
            assert!(t.count() >= 1);
        }
    }

    #[test]
    fn small_blobs_never_vanish() {
        for n in 1..=5 {
            let mut m = Mask::new(9, 9);
            draw_rect(&mut m, 2, 2, 2 + n, 2 + n);
            let t = check(&m);
            assert!(
                t.count() >= 1 && t.count() <= n as usize,
                "{n}x{n} -> {}",
                t.count()
            );
        }
        let mut m = Mask::new(9, 9);
        draw_rect(&mut m, 3, 3, 6, 6);
        assert_eq!(thin(&m).count(), 3, "a 3x3 dot thins to a three-pixel stub");
    }

    #[test]
    fn two_pixel_thick_diagonal_survives() {
        let mut m = Mask::new(20, 20);
        for i in 2..17 {
            m.set(i, i, true);
            m.set(i + 1, i, true);
        }
        let t = check(&m);
        assert!(t.count() >= 14);
    }

    #[test]
    fn thick_horizontal_line_thins_to_one_pixel_line() {
        let mut m = Mask::new(80, 20);
        // Five pixels thick: rows 8..=12.
        draw_rect(&mut m, 10, 8, 70, 13);
        let t = check(&m);
        let xs: Vec<i64> = (0..80).filter(|&x| (0..20).any(|y| t.get(x, y))).collect();
        let span = xs.last().unwrap() - xs.first().unwrap() + 1;
        assert!(span as f64 >= 0.8 * 60.0, "span {span}");
        // One pixel per column away from the ends.
        for x in 15..65 {
            assert_eq!((0..20).filter(|&y| t.get(x, y)).count(), 1, "column {x}");
            assert!(t.get(x, 10), "centre row at column {x}");
        }
    }

    #[test]
    fn ring_stays_a_ring() {
        let mut m = Mask::new(40, 40);
        draw_ring(&mut m, (20.0, 20.0), 9.0, 13.0);
        let t = check(&m);
        assert_eq!(components(&t, false), 2);
        // Every skeleton pixel has exactly two neighbours: a closed curve.
        for y in 0..40 {
            for x in 0..40 {
                if t.get(x, y) {
                    assert_eq!(neighbourhood(&t, x, y).count_ones(), 2, "({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn shapes_touching_the_border_keep_topology() {
        let mut m = Mask::new(30, 12);
        draw_rect(&mut m, 0, 0, 30, 4);
        draw_rect(&mut m, 0, 0, 4, 12);
        draw_rect(&mut m, 26, 8, 30, 12);
        check(&m);
    }

    #[test]
    fn assorted_shapes_keep_topology_and_are_thin() {
        let mut shapes = Vec::new();
        let mut t_shape = Mask::new(50, 50);
        draw_segment(&mut t_shape, (5.0, 10.0), (45.0, 10.0), 2.5);
        draw_segment(&mut t_shape, (25.0, 10.0), (25.0, 45.0), 2.5);
        shapes.push(t_shape);
        let mut x_shape = Mask::new(50, 50);
        draw_segment(&mut x_shape, (5.0, 5.0), (45.0, 45.0), 3.0);
        draw_segment(&mut x_shape, (45.0, 5.0), (5.0, 45.0), 3.0);
        shapes.push(x_shape);
        let mut figure_eight = Mask::new(60, 40);
        draw_ring(&mut figure_eight, (20.0, 20.0), 7.0, 10.0);
        draw_ring(&mut figure_eight, (38.0, 20.0), 7.0, 10.0);
        shapes.push(figure_eight);
        let mut zigzag = Mask::new(60, 30);
        for i in 0..5 {
            let x0 = 5.0 + 10.0 * i as f64;
            let (y0, y1) = if i % 2 == 0 { (5.0, 25.0) } else { (25.0, 5.0) };
            draw_segment(&mut zigzag, (x0, y0), (x0 + 10.0, y1), 1.8);
        }
        shapes.push(zigzag);
        for s in &shapes {
            check(s);
        }
    }

    #[test]
    fn deterministic() {
        let mut m = Mask::new(50, 50);
        draw_segment(&mut m, (5.0, 5.0), (45.0, 40.0), 3.3);
        draw_ring(&mut m, (25.0, 25.0), 10.0, 12.5);
        assert_eq!(thin(&m), thin(&m));
    }
}
