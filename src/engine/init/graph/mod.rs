//! The skeleton graph (paper section 3.1): nodes at line ends and junctions of the one-pixel
//! skeleton, edges along the pixel chains between them, ready to be partitioned into strokes.
//!
//! Owns [`SkeletonGraph`] (its nodes, edges and degree queries) and the three steps on it,
//! one submodule each: [`build_graph`] (`build`: skeleton mask → graph), [`prune_spurs`]
//! (`prune`: drop the short branches thinning leaves on thick strokes) and
//! [`merge_degree_two`] (`merge`: dissolve nodes that only continue a line).
//!
//! Algorithm: skeleton pixels with exactly two skeleton 8-neighbours are chain pixels, the
//! others node pixels (8-adjacent junction pixels merged into one node); each chain becomes an
//! edge whose path runs from node `a`'s position through the chain's pixel centres to node
//! `b`'s position, and components made only of chain pixels become a loop anchor with one
//! self-loop edge (details in `build`).
//!
//! Behaviour worth knowing:
//! - A chain that leaves a junction cluster and comes straight back to it with every pixel
//!   touching the cluster (a one- or two-pixel "triangle" thinning artefact) is absorbed into
//!   the cluster instead of becoming a self-loop.
//! - A junction cluster with no edge is reported as [`NodeKind::Isolated`] (e.g. an unthinned
//!   blob), one with a single edge as [`NodeKind::End`]; one with two edges stays a junction
//!   until [`merge_degree_two`].
//! - Crossings: two thick strokes crossing at (near) right angles, a plus or a 45° X, thin to
//!   one junction cluster with four edges; strokes crossing at a shallow angle thin to *two*
//!   three-way junctions joined by a short bridge edge (the skeleton of a long overlap is a
//!   short bar). Neither pruning nor merging joins junctions, so the result stays 4 or 3 + 3
//!   (four branch ends either way); the stroke partition deals with the bridge.
//! - Dots: a one-pixel skeleton is an [`NodeKind::Isolated`] node; a 3x3 ink dot thins to a
//!   three-pixel stub and so gives a tiny edge (length < 3) between two end nodes, which
//!   pruning never removes.
//! - Pixels: in [`build_graph`]'s output every skeleton pixel lies in exactly one node's
//!   `pixels` or in exactly one edge path's interior (the points between its two ends). After
//!   [`merge_degree_two`] a dissolved node survives only as its `pos` inside the joined path.
//! - Indices are not stable: [`prune_spurs`] and [`merge_degree_two`] compact the node and
//!   edge vectors (keeping their relative order).
//!
//! Limits: positions are pixel centres (no sub-pixel refinement), and the graph is only as
//! good as the skeleton; a mask that is not one pixel wide is accepted (nothing panics) but
//! gives large junction clusters.

mod build;
mod merge;
mod prune;
#[cfg(test)]
mod test_support;

pub use build::build_graph;
pub use merge::merge_degree_two;
pub use prune::prune_spurs;

use kurbo::Point;

/// Label of a pixel that belongs to no node.
const NO_NODE: usize = usize::MAX;

/// The role of a node in the skeleton graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NodeKind {
    /// A line end: one edge end.
    End,
    /// A meeting of three or more branches (or, straight from [`build_graph`], a junction
    /// cluster with exactly two edges, which [`merge_degree_two`] dissolves).
    Junction,
    /// A skeleton component without edges (a dot).
    Isolated,
    /// The chosen point of a closed curve without ends or junctions; it carries one self-loop.
    LoopAnchor,
}

/// A node: a line end, a junction (possibly several merged pixels), a dot or a loop anchor.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    /// Position in pixel coordinates: the mean of the centres of `pixels`.
    pub pos: Point,
    /// The skeleton pixels `(x, y)` of the node, in raster order.
    pub pixels: Vec<(u32, u32)>,
    /// The node's role.
    pub kind: NodeKind,
}

/// An edge: a chain of skeleton pixels between two nodes (`a == b` for a self-loop).
#[derive(Clone, Debug, PartialEq)]
pub struct Edge {
    /// Node at the start of `path`.
    pub a: usize,
    /// Node at the end of `path`.
    pub b: usize,
    /// From `nodes[a].pos` through the chain's pixel centres to `nodes[b].pos`.
    pub path: Vec<Point>,
}

/// The graph of a skeleton: nodes and the pixel chains between them.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct SkeletonGraph {
    /// Width of the skeleton mask, in pixels.
    pub width: u32,
    /// Height of the skeleton mask, in pixels.
    pub height: u32,
    /// Nodes, numbered in raster order of their first pixel by [`build_graph`].
    pub nodes: Vec<Node>,
    /// Edges; `a` and `b` index `nodes`.
    pub edges: Vec<Edge>,
}

impl SkeletonGraph {
    /// Number of edge ends at node `n` (a self-loop counts 2); 0 for a node that does not exist.
    pub fn degree(&self, n: usize) -> usize {
        self.edges
            .iter()
            .map(|e| usize::from(e.a == n) + usize::from(e.b == n))
            .sum()
    }

    /// Indices of the edges incident to node `n`, ascending, each listed once (a self-loop too).
    pub fn edges_at(&self, n: usize) -> Vec<usize> {
        self.edges
            .iter()
            .enumerate()
            .filter(|(_, e)| e.a == n || e.b == n)
            .map(|(i, _)| i)
            .collect()
    }

    /// Length of edge `e`'s path (sum of its segment lengths); 0 for an edge that does not exist.
    pub fn edge_length(&self, e: usize) -> f64 {
        self.edges.get(e).map_or(0.0, |e| polyline_length(&e.path))
    }

    /// Edge ends at every node, indexed like `nodes` (ends at missing nodes are ignored).
    fn degrees(&self) -> Vec<usize> {
        let mut deg = vec![0; self.nodes.len()];
        for e in &self.edges {
            for n in [e.a, e.b] {
                if let Some(d) = deg.get_mut(n) {
                    *d += 1;
                }
            }
        }
        deg
    }
}

fn polyline_length(path: &[Point]) -> f64 {
    path.windows(2).map(|w| w[0].distance(w[1])).sum()
}

/// Drops dead nodes and edges (and edges touching dead or missing nodes), renumbering the
/// rest in order.
fn compact(g: &mut SkeletonGraph, node_alive: &[bool], edge_alive: &[bool]) {
    let mut new_index = vec![NO_NODE; g.nodes.len()];
    let mut next = 0;
    for (i, slot) in new_index.iter_mut().enumerate() {
        if node_alive.get(i).copied().unwrap_or(true) {
            *slot = next;
            next += 1;
        }
    }
    let nodes = std::mem::take(&mut g.nodes);
    g.nodes = nodes
        .into_iter()
        .enumerate()
        .filter(|(i, _)| new_index[*i] != NO_NODE)
        .map(|(_, n)| n)
        .collect();
    let edges = std::mem::take(&mut g.edges);
    g.edges = edges
        .into_iter()
        .enumerate()
        .filter_map(|(i, mut e)| {
            let alive = edge_alive.get(i).copied().unwrap_or(true);
            let a = new_index.get(e.a).copied().unwrap_or(NO_NODE);
            let b = new_index.get(e.b).copied().unwrap_or(NO_NODE);
            if !alive || a == NO_NODE || b == NO_NODE {
                return None;
            }
            e.a = a;
            e.b = b;
            Some(e)
        })
        .collect();
}

#[cfg(test)]
mod tests {
    use super::test_support::*;
    use super::*;
    use crate::engine::init::skeleton::test_support::{draw_rect, draw_ring, draw_segment};
    use crate::engine::init::Mask;

    #[test]
    fn partition_and_determinism_on_a_busy_drawing() {
        let mut m = Mask::new(120, 90);
        draw_segment(&mut m, (5.0, 5.0), (115.0, 80.0), 3.2);
        draw_segment(&mut m, (110.0, 8.0), (8.0, 85.0), 2.1);
        draw_ring(&mut m, (60.0, 45.0), 15.0, 18.5);
        draw_ring(&mut m, (95.0, 30.0), 4.0, 6.0);
        draw_rect(&mut m, 10, 60, 40, 66);
        draw_rect(&mut m, 100, 70, 103, 73);
        let (skel, g) = graph_of(&m);
        let (skel2, g2) = graph_of(&m);
        assert_eq!(skel, skel2);
        assert_eq!(g, g2);
        assert_eq!(pruned(g.clone(), 3.0), pruned(g2, 3.0));
        let mut merged = g.clone();
        merge_degree_two(&mut merged);
        assert_consistent(&merged);
        for (n, node) in merged.nodes.iter().enumerate() {
            let d = merged.degree(n);
            match node.kind {
                NodeKind::Isolated => assert_eq!(d, 0),
                NodeKind::LoopAnchor => assert_eq!(d, 2),
                NodeKind::End => assert_eq!(d, 1),
                NodeKind::Junction => assert!(d >= 3),
            }
        }
        let total: f64 = (0..g.edges.len()).map(|e| g.edge_length(e)).sum();
        assert!(total > skel.count() as f64 * 0.5);
    }
}
