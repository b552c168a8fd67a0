//! Spur pruning on the skeleton graph: the short branches that thinning leaves where a thick
//! stroke's outline has a bump, a flared end or a corner.
//!
//! Owns [`prune_spurs`].
//!
//! Algorithm: pass-through nodes are dissolved first ([`merge_degree_two`]). Then, in rounds,
//! every edge from a junction to an end whose path is shorter than the threshold (a factor
//! times the half-width at the junction) is a candidate; the shortest go first, and a junction
//! only loses a spur while it keeps at least two other edge ends. The round's spurs and their
//! end nodes are removed, the junctions left with two edges dissolved, and the rounds repeat
//! until one removes nothing.
//!
//! Limits: a spur is judged by its path length against the half-width at its junction alone;
//! edges between two ends (a short whole stroke) or between two junctions (a bridge) are never
//! removed, and a component never loses its last edge.

use super::{compact, merge_degree_two, polyline_length, NodeKind, SkeletonGraph};
use kurbo::Point;

/// Fewest edge ends at a junction from which a spur may be cut (it keeps at least two).
const MIN_JUNCTION_DEGREE_FOR_PRUNING: usize = 3;

/// Removes short spurs: edges from a [`NodeKind::Junction`] to an [`NodeKind::End`] whose
/// path is shorter than `factor * half_width_at(junction pos)`, together with their end
/// node, then dissolves the junctions left with two edges ([`merge_degree_two`]); repeats
/// until nothing changes. Returns the number of edges removed.
///
/// Starts with [`merge_degree_two`], so pass-through nodes never count as junctions. Per
/// round the shortest candidates go first, and a junction only loses a spur while it has at
/// least three edge ends, so it never drops below two and a component never loses its last
/// edge; edges between two ends (a short whole stroke) and between two junctions are never
/// removed. A non-finite or negative threshold removes nothing. Node and edge indices are
/// not stable across this call.
pub fn prune_spurs(
    g: &mut SkeletonGraph,
    half_width_at: impl Fn(Point) -> f64,
    factor: f64,
) -> usize {
    merge_degree_two(g);
    let mut removed = 0;
    loop {
        let mut deg = g.degrees();
        let mut candidates: Vec<(f64, usize, usize, usize)> = Vec::new();
        for (i, e) in g.edges.iter().enumerate() {
            if e.a == e.b || e.a >= g.nodes.len() || e.b >= g.nodes.len() {
                continue;
            }
            let (ka, kb) = (g.nodes[e.a].kind, g.nodes[e.b].kind);
            let (junction, end) = match (ka, kb) {
                (NodeKind::Junction, NodeKind::End) => (e.a, e.b),
                (NodeKind::End, NodeKind::Junction) => (e.b, e.a),
                _ => continue,
            };
            let limit = factor * half_width_at(g.nodes[junction].pos);
            let len = polyline_length(&e.path);
            if len < limit {
                candidates.push((len, i, junction, end));
            }
        }
        candidates.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
        let mut node_alive = vec![true; g.nodes.len()];
        let mut edge_alive = vec![true; g.edges.len()];
        let mut round = 0;
        for (_, i, junction, end) in candidates {
            if deg[junction] >= MIN_JUNCTION_DEGREE_FOR_PRUNING && deg[end] == 1 {
                edge_alive[i] = false;
                node_alive[end] = false;
                deg[junction] -= 1;
                deg[end] = 0;
                round += 1;
            }
        }
        if round == 0 {
            return removed;
        }
        removed += round;
        compact(g, &node_alive, &edge_alive);
        merge_degree_two(g);
    }
}

#[cfg(test)]
mod tests {
    use super::super::build_graph;
    use super::super::test_support::*;
    use super::*;
    use crate::engine::init::skeleton::test_support::{draw_rect, draw_ring, draw_segment};
    use crate::engine::init::Mask;

    /// Edges before and after pruning with half width `hw`.
    fn prune_counts(m: &Mask, hw: f64) -> (usize, usize, SkeletonGraph) {
        let (_, g) = graph_of(m);
        let before = g.edges.len();
        let (g, removed) = pruned(g, hw);
        // Each removal dissolves at most one junction, joining two edges into one.
        assert!(before - g.edges.len() <= 2 * removed);
        (before, g.edges.len(), g)
    }

    #[test]
    fn thick_l_and_square_ends_thin_without_spurs() {
        // Zhang–Suen with tip support leaves no corner spurs on square-ended bars; the end
        // of the stroke may bend towards one corner instead (documented in the skeleton).
        let mut m = Mask::new(80, 80);
        draw_rect(&mut m, 10, 10, 70, 19);
        draw_rect(&mut m, 61, 10, 70, 70);
        let (before, after, g) = prune_counts(&m, 4.5);
        assert_eq!((before, after), (1, 1));
        assert_eq!(count_kind(&g, NodeKind::End), 2);
    }

    #[test]
    fn spurs_of_a_thick_l_and_a_thick_line_end_are_pruned() {
        // A thick L whose outer corner carries a small bump: one spur at the corner.
        let mut m = Mask::new(60, 60);
        draw_rect(&mut m, 5, 5, 55, 16);
        draw_rect(&mut m, 44, 5, 55, 55);
        draw_rect(&mut m, 53, 3, 57, 7);
        let (before, after, g) = prune_counts(&m, 5.5);
        assert_eq!((before, after), (3, 1), "{:?}", g.nodes);
        assert_eq!(count_kind(&g, NodeKind::End), 2);
        assert_eq!(count_kind(&g, NodeKind::Junction), 0);
        assert!(g.edge_length(0) > 70.0);
        // A thick line whose end flares into two ears: a fork of two short branches; the
        // shorter is pruned and the other continues the stroke.
        let mut m = Mask::new(60, 30);
        draw_rect(&mut m, 5, 5, 50, 16);
        draw_rect(&mut m, 48, 4, 52, 8);
        draw_rect(&mut m, 48, 13, 52, 17);
        let (before, after, g) = prune_counts(&m, 5.5);
        assert_eq!((before, after), (3, 1));
        assert!(g.edge_length(0) > 40.0);
        // A thick line with a bumpy outline: a spur per bump, all pruned.
        let mut m = Mask::new(100, 40);
        for i in 0..90 {
            let x = 5.0 + i as f64;
            let r = 4.0 + 1.2 * (i as f64 * 0.7).sin();
            draw_segment(&mut m, (x, 20.0), (x + 1.0, 20.0), r);
        }
        let (before, after, g) = prune_counts(&m, 4.0);
        assert!(before >= 5, "{before} edges before pruning");
        assert_eq!(after, 1);
        assert!(g.edge_length(0) > 80.0);
        // With a tiny threshold nothing goes.
        let (_, g) = graph_of(&m);
        let (g2, removed) = pruned(g.clone(), 0.1);
        assert_eq!(removed, 0);
        assert_eq!(g2.edges.len(), g.edges.len());
    }

    #[test]
    fn prune_keeps_whole_short_strokes_and_last_edges() {
        // A short stroke between two ends is never pruned.
        let m = mask_from(&["....", ".##.", "...."]);
        let mut g = build_graph(&m);
        assert_eq!(prune_spurs(&mut g, |_| 100.0, 10.0), 0);
        assert_eq!(g.edges.len(), 1);
        // A Y whose three branches are all short keeps two of them, joined into one edge.
        let m = mask_from(&["#...#", ".#.#.", "..#..", "..#..", "....."]);
        let mut g = build_graph(&m);
        assert_eq!(g.edges.len(), 3);
        let removed = prune_spurs(&mut g, |_| 100.0, 10.0);
        assert_eq!(removed, 1);
        assert_eq!(g.edges.len(), 1);
        assert_eq!(count_kind(&g, NodeKind::End), 2);
        assert_consistent(&g);
        // NaN or negative thresholds remove nothing.
        let mut g = build_graph(&m);
        assert_eq!(prune_spurs(&mut g, |_| f64::NAN, 1.0), 0);
        assert_eq!(prune_spurs(&mut g, |_| 1.0, -1.0), 0);
    }

    #[test]
    fn ring_with_a_spur_becomes_a_loop() {
        let mut m = Mask::new(50, 50);
        draw_ring(&mut m, (25.0, 25.0), 9.0, 13.0);
        // A short stub sticking out of the ring.
        draw_segment(&mut m, (25.5, 12.0), (25.5, 8.0), 2.0);
        let (_, g) = graph_of(&m);
        assert!(count_kind(&g, NodeKind::Junction) >= 1, "{:?}", g.nodes);
        let (g, removed) = pruned(g, 4.0);
        assert!(removed >= 1);
        assert_eq!(g.nodes.len(), 1);
        assert_eq!(g.nodes[0].kind, NodeKind::LoopAnchor);
        assert_eq!(g.edges.len(), 1);
        assert_eq!((g.edges[0].a, g.edges[0].b), (0, 0));
    }
}
