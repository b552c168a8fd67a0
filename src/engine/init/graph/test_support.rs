//! Mask literals and graph consistency checks shared by the skeleton graph's unit tests.

use super::build::PIXEL_CENTRE;
use super::{build_graph, prune_spurs, NodeKind, SkeletonGraph};
use crate::engine::init::skeleton::thin;
use crate::engine::init::Mask;

/// Spur threshold used with the test strokes: `SPUR_FACTOR * half width`.
const SPUR_FACTOR: f64 = 2.0;

pub(super) fn mask_from(rows: &[&str]) -> Mask {
    let mut m = Mask::new(rows[0].len() as u32, rows.len() as u32);
    for (y, row) in rows.iter().enumerate() {
        for (x, c) in row.chars().enumerate() {
            m.set(x as i64, y as i64, c == '#');
        }
    }
    m
}

pub(super) fn count_kind(g: &SkeletonGraph, kind: NodeKind) -> usize {
    g.nodes.iter().filter(|n| n.kind == kind).count()
}

/// Edge ends are valid nodes and every path runs from `a`'s position to `b`'s.
pub(super) fn assert_consistent(g: &SkeletonGraph) {
    for e in &g.edges {
        assert!(e.a < g.nodes.len() && e.b < g.nodes.len());
        assert!(e.path.len() >= 2);
        assert_eq!(e.path[0], g.nodes[e.a].pos);
        assert_eq!(*e.path.last().unwrap(), g.nodes[e.b].pos);
    }
}

/// Every skeleton pixel lies in exactly one node or one edge-path interior.
pub(super) fn assert_partition(skel: &Mask, g: &SkeletonGraph) {
    assert_consistent(g);
    let mut hits = vec![0u32; skel.data.len()];
    let w = skel.width as usize;
    for n in &g.nodes {
        for &(x, y) in &n.pixels {
            hits[y as usize * w + x as usize] += 1;
        }
    }
    for e in &g.edges {
        for p in &e.path[1..e.path.len() - 1] {
            assert_eq!(p.x.fract(), PIXEL_CENTRE);
            assert_eq!(p.y.fract(), PIXEL_CENTRE);
            hits[p.y as usize * w + p.x as usize] += 1;
        }
    }
    for (i, (&h, &ink)) in hits.iter().zip(&skel.data).enumerate() {
        assert_eq!(h, u32::from(ink), "pixel ({}, {})", i % w, i / w);
    }
}

pub(super) fn graph_of(m: &Mask) -> (Mask, SkeletonGraph) {
    let skel = thin(m);
    let g = build_graph(&skel);
    assert_partition(&skel, &g);
    (skel, g)
}

pub(super) fn pruned(mut g: SkeletonGraph, half_width: f64) -> (SkeletonGraph, usize) {
    let removed = prune_spurs(&mut g, |_| half_width, SPUR_FACTOR);
    assert_consistent(&g);
    (g, removed)
}
