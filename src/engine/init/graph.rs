//! The skeleton graph (paper section 3.1): nodes at line ends and junctions of the one-pixel
//! skeleton, edges along the pixel chains between them, ready to be partitioned into strokes.
//!
//! Owns [`SkeletonGraph`] and the three steps on it: [`build_graph`] (skeleton mask → graph),
//! [`prune_spurs`] (drop the short branches thinning leaves on thick strokes) and
//! [`merge_degree_two`] (dissolve nodes that only continue a line).
//!
//! Algorithm: every skeleton pixel with exactly two skeleton 8-neighbours is a *chain* pixel;
//! the others are *node* pixels (one neighbour: end, none: isolated, three or more: junction,
//! with 8-adjacent junction pixels merged into one node at the mean of their centres). Nodes
//! are numbered in raster order of their first pixel; each chain is traced once, from the
//! lower-numbered node, and becomes an edge whose path runs from node `a`'s position through
//! the chain's pixel centres to node `b`'s position; components made only of chain pixels
//! become a loop anchor with one self-loop edge.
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

use super::skeleton::NEIGHBOURS;
use super::Mask;
use kurbo::Point;

/// Offset from a pixel's integer corner to its centre: pixel (i, j) is centred at
/// (i + 0.5, j + 0.5).
const PIXEL_CENTRE: f64 = 0.5;
/// Skeleton neighbours of a chain pixel.
const CHAIN_DEGREE: u8 = 2;
/// Skeleton neighbours of an end pixel.
const END_DEGREE: u8 = 1;
/// Fewest edge ends at a junction from which a spur may be cut (it keeps at least two).
const MIN_JUNCTION_DEGREE_FOR_PRUNING: usize = 3;
/// Edge ends at a node that [`merge_degree_two`] dissolves.
const PASS_THROUGH_DEGREE: usize = 2;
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

fn pixel_centre(x: usize, y: usize) -> Point {
    Point::new(x as f64 + PIXEL_CENTRE, y as f64 + PIXEL_CENTRE)
}

/// Pixel-index view of a mask for graph building.
struct Grid<'a> {
    mask: &'a Mask,
    w: usize,
    h: usize,
}

impl Grid<'_> {
    fn ink(&self, i: usize) -> bool {
        self.mask.data.get(i).copied().unwrap_or(false)
    }

    /// Ink 8-neighbours of pixel `i`, in `NEIGHBOURS` order.
    fn ink_neighbours(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        let (x, y) = ((i % self.w) as i64, (i / self.w) as i64);
        NEIGHBOURS.iter().filter_map(move |&(dx, dy)| {
            let (qx, qy) = (x + dx, y + dy);
            if qx < 0 || qy < 0 || qx >= self.w as i64 || qy >= self.h as i64 {
                return None;
            }
            let q = qy as usize * self.w + qx as usize;
            self.ink(q).then_some(q)
        })
    }
}

/// An edge while building: end nodes and the chain pixels between them.
struct RawEdge {
    a: usize,
    b: usize,
    interior: Vec<usize>,
}

/// Builds the graph of a one-pixel skeleton (see the module docs for the rules).
///
/// Deterministic: nodes are numbered in raster order of their first pixel, edges in the
/// order they are found (by node, then node pixel, then neighbour N, NE, E, SE, S, SW, W, NW),
/// loop anchors after all other nodes. Accepts any mask; a buffer shorter than
/// `width * height` reads as background beyond its end.
pub fn build_graph(skel: &Mask) -> SkeletonGraph {
    let (w, h) = (skel.width as usize, skel.height as usize);
    let mut graph = SkeletonGraph {
        width: skel.width,
        height: skel.height,
        ..SkeletonGraph::default()
    };
    if w == 0 || h == 0 {
        return graph;
    }
    let grid = Grid { mask: skel, w, h };
    let n = w * h;
    let deg: Vec<u8> = (0..n)
        .map(|i| {
            if grid.ink(i) {
                grid.ink_neighbours(i).count() as u8
            } else {
                0
            }
        })
        .collect();

    // Node pixels, in raster order; junction pixels flood-filled into clusters.
    let mut label = vec![NO_NODE; n];
    let mut node_pixels: Vec<Vec<usize>> = Vec::new();
    let mut kinds: Vec<NodeKind> = Vec::new();
    for i in 0..n {
        if !grid.ink(i) || deg[i] == CHAIN_DEGREE || label[i] != NO_NODE {
            continue;
        }
        let id = node_pixels.len();
        label[i] = id;
        let (pixels, kind) = match deg[i] {
            0 => (vec![i], NodeKind::Isolated),
            END_DEGREE => (vec![i], NodeKind::End),
            _ => {
                let mut cluster = vec![i];
                let mut next = 0;
                while next < cluster.len() {
                    let p = cluster[next];
                    next += 1;
                    for q in grid.ink_neighbours(p) {
                        if deg[q] > CHAIN_DEGREE && label[q] == NO_NODE {
                            label[q] = id;
                            cluster.push(q);
                        }
                    }
                }
                cluster.sort_unstable();
                (cluster, NodeKind::Junction)
            }
        };
        node_pixels.push(pixels);
        kinds.push(kind);
    }

    // Chains and direct node-node contacts, traced from the lower-numbered node.
    let mut visited = vec![false; n];
    let mut raw: Vec<RawEdge> = Vec::new();
    for node in 0..node_pixels.len() {
        let mut absorbed = Vec::new();
        let mut touched: Vec<usize> = Vec::new();
        for &s in &node_pixels[node] {
            for q in grid.ink_neighbours(s) {
                if label[q] == NO_NODE {
                    if visited[q] {
                        continue;
                    }
                    let (end, interior) = trace(&grid, &label, &mut visited, node, s, q);
                    let artefact = end == node
                        && kinds[node] == NodeKind::Junction
                        && interior
                            .iter()
                            .all(|&p| grid.ink_neighbours(p).any(|r| label[r] == node));
                    if artefact {
                        absorbed.extend(interior);
                    } else {
                        raw.push(RawEdge {
                            a: node,
                            b: end,
                            interior,
                        });
                    }
                } else if label[q] > node && !touched.contains(&label[q]) {
                    touched.push(label[q]);
                    raw.push(RawEdge {
                        a: node,
                        b: label[q],
                        interior: Vec::new(),
                    });
                }
            }
        }
        if !absorbed.is_empty() {
            for &p in &absorbed {
                label[p] = node;
            }
            node_pixels[node].extend(absorbed);
            node_pixels[node].sort_unstable();
        }
    }

    // Components of chain pixels only: closed loops, anchored at their first raster pixel.
    for i in 0..n {
        if !grid.ink(i) || label[i] != NO_NODE || visited[i] {
            continue;
        }
        let id = node_pixels.len();
        label[i] = id;
        node_pixels.push(vec![i]);
        kinds.push(NodeKind::LoopAnchor);
        if let Some(q) = grid.ink_neighbours(i).next() {
            let (end, interior) = trace(&grid, &label, &mut visited, id, i, q);
            raw.push(RawEdge {
                a: id,
                b: end,
                interior,
            });
        }
    }

    // Positions, then the final nodes and edges.
    let centre = |p: usize| pixel_centre(p % w, p / w);
    graph.nodes = node_pixels
        .iter()
        .zip(&kinds)
        .map(|(pixels, &kind)| {
            let sum = pixels.iter().fold((0.0, 0.0), |(sx, sy), &p| {
                (sx + centre(p).x, sy + centre(p).y)
            });
            let count = pixels.len().max(1) as f64;
            Node {
                pos: Point::new(sum.0 / count, sum.1 / count),
                pixels: pixels
                    .iter()
                    .map(|&p| ((p % w) as u32, (p / w) as u32))
                    .collect(),
                kind,
            }
        })
        .collect();
    graph.edges = raw
        .into_iter()
        .map(|r| {
            let mut path = Vec::with_capacity(r.interior.len() + 2);
            path.push(graph.nodes[r.a].pos);
            path.extend(r.interior.iter().map(|&p| centre(p)));
            path.push(graph.nodes[r.b].pos);
            Edge {
                a: r.a,
                b: r.b,
                path,
            }
        })
        .collect();

    // Junction clusters that turned out to have fewer than two edges.
    let degrees = graph.degrees();
    for (node, &d) in graph.nodes.iter_mut().zip(&degrees) {
        if node.kind == NodeKind::Junction {
            match d {
                0 => node.kind = NodeKind::Isolated,
                1 => node.kind = NodeKind::End,
                _ => {}
            }
        }
    }
    graph
}

/// Follows the chain that leaves node pixel `s` (of node `start`) through chain pixel `c`,
/// marking its pixels visited; returns the node it ends at and the chain pixels in order.
fn trace(
    grid: &Grid<'_>,
    label: &[usize],
    visited: &mut [bool],
    start: usize,
    s: usize,
    c: usize,
) -> (usize, Vec<usize>) {
    let mut interior = vec![c];
    visited[c] = true;
    let (mut prev, mut cur) = (s, c);
    loop {
        // A chain pixel has exactly two ink neighbours; take the one we did not come from.
        let Some(next) = grid.ink_neighbours(cur).find(|&q| q != prev) else {
            // Unreachable for a chain pixel; close the edge at its start rather than panic.
            return (start, interior);
        };
        if label[next] != NO_NODE {
            return (label[next], interior);
        }
        if visited[next] {
            // Unreachable: chains are traced whole, once. Close at the start rather than loop.
            return (start, interior);
        }
        visited[next] = true;
        interior.push(next);
        prev = cur;
        cur = next;
    }
}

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

/// Dissolves every [`NodeKind::End`] or [`NodeKind::Junction`] node with exactly two edge
/// ends: its two edges are joined into one (paths concatenated, the first edge's direction
/// kept, the shared point not repeated). A node whose two ends belong to one self-loop
/// becomes a [`NodeKind::LoopAnchor`] instead. Loop anchors and isolated nodes are left
/// alone. Node and edge indices are not stable across this call: dissolved nodes and joined
/// edges are removed and the rest renumbered in order (edges whose nodes are missing are
/// dropped).
pub fn merge_degree_two(g: &mut SkeletonGraph) {
    let nn = g.nodes.len();
    let mut incident: Vec<Vec<usize>> = vec![Vec::new(); nn];
    let mut edge_alive = vec![true; g.edges.len()];
    for (i, e) in g.edges.iter().enumerate() {
        if e.a < nn && e.b < nn {
            incident[e.a].push(i);
            incident[e.b].push(i);
        } else {
            edge_alive[i] = false;
        }
    }
    let mut node_alive = vec![true; nn];
    for n in 0..nn {
        if !matches!(g.nodes[n].kind, NodeKind::End | NodeKind::Junction)
            || incident[n].len() != PASS_THROUGH_DEGREE
        {
            continue;
        }
        let (i, j) = (incident[n][0], incident[n][1]);
        if i == j {
            g.nodes[n].kind = NodeKind::LoopAnchor;
            continue;
        }
        let (e1, e2) = (i.min(j), i.max(j));
        let second = std::mem::replace(
            &mut g.edges[e2],
            Edge {
                a: NO_NODE,
                b: NO_NODE,
                path: Vec::new(),
            },
        );
        let first = &mut g.edges[e1];
        let far = if second.a == n { second.b } else { second.a };
        if first.b == n {
            // first: x → n; append second oriented n → far.
            let mut tail = second.path;
            if second.a != n {
                tail.reverse();
            }
            first.path.extend(tail.into_iter().skip(1));
            first.b = far;
        } else {
            // first: n → x; prepend second oriented far → n.
            let mut head = second.path;
            if second.b != n {
                head.reverse();
            }
            head.extend(first.path.drain(..).skip(1));
            first.path = head;
            first.a = far;
        }
        edge_alive[e2] = false;
        node_alive[n] = false;
        incident[n].clear();
        if let Some(slot) = incident[far].iter_mut().find(|x| **x == e2) {
            *slot = e1;
        }
    }
    compact(g, &node_alive, &edge_alive);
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
    use super::*;
    use crate::engine::init::skeleton::test_support::{draw_rect, draw_ring, draw_segment};
    use crate::engine::init::skeleton::thin;

    /// Spur threshold used with the test strokes: `SPUR_FACTOR * half width`.
    const SPUR_FACTOR: f64 = 2.0;

    fn mask_from(rows: &[&str]) -> Mask {
        let mut m = Mask::new(rows[0].len() as u32, rows.len() as u32);
        for (y, row) in rows.iter().enumerate() {
            for (x, c) in row.chars().enumerate() {
                m.set(x as i64, y as i64, c == '#');
            }
        }
        m
    }

    fn count_kind(g: &SkeletonGraph, kind: NodeKind) -> usize {
        g.nodes.iter().filter(|n| n.kind == kind).count()
    }

    /// Edge ends are valid nodes and every path runs from `a`'s position to `b`'s.
    fn assert_consistent(g: &SkeletonGraph) {
        for e in &g.edges {
            assert!(e.a < g.nodes.len() && e.b < g.nodes.len());
            assert!(e.path.len() >= 2);
            assert_eq!(e.path[0], g.nodes[e.a].pos);
            assert_eq!(*e.path.last().unwrap(), g.nodes[e.b].pos);
        }
    }

    /// Every skeleton pixel lies in exactly one node or one edge-path interior.
    fn assert_partition(skel: &Mask, g: &SkeletonGraph) {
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

    fn graph_of(m: &Mask) -> (Mask, SkeletonGraph) {
        let skel = thin(m);
        let g = build_graph(&skel);
        assert_partition(&skel, &g);
        (skel, g)
    }

    fn pruned(mut g: SkeletonGraph, half_width: f64) -> (SkeletonGraph, usize) {
        let removed = prune_spurs(&mut g, |_| half_width, SPUR_FACTOR);
        assert_consistent(&g);
        (g, removed)
    }

    /// Total edge ends at junctions, not counting edges between two junctions.
    fn junction_branch_ends(g: &SkeletonGraph) -> usize {
        g.edges
            .iter()
            .map(|e| {
                let ja = g.nodes[e.a].kind == NodeKind::Junction;
                let jb = g.nodes[e.b].kind == NodeKind::Junction;
                if ja && jb {
                    0
                } else {
                    usize::from(ja) + usize::from(jb)
                }
            })
            .sum()
    }

    #[test]
    fn empty_and_tiny() {
        for (w, h) in [(0, 0), (0, 4), (4, 0), (1, 1), (5, 5)] {
            let g = build_graph(&Mask::new(w, h));
            assert!(g.nodes.is_empty() && g.edges.is_empty());
            assert_eq!((g.width, g.height), (w, h));
        }
        let g = build_graph(&mask_from(&["#"]));
        assert_eq!(g.nodes.len(), 1);
        assert_eq!(g.nodes[0].kind, NodeKind::Isolated);
        assert_eq!(g.nodes[0].pos, Point::new(0.5, 0.5));
        assert!(g.edges.is_empty());
        // A buffer shorter than its size reads as background.
        let bad = Mask {
            width: 3,
            height: 3,
            data: vec![true; 2],
        };
        let g = build_graph(&bad);
        assert_eq!((g.nodes.len(), g.edges.len()), (2, 1));
        assert_eq!(g.degree(7), 0);
        assert!(g.edges_at(7).is_empty());
        assert_eq!(g.edge_length(7), 0.0);
    }

    #[test]
    fn unthinned_blobs_do_not_panic() {
        for (w, h) in [(2, 2), (3, 3), (6, 4), (9, 9)] {
            let m = Mask {
                width: w,
                height: h,
                data: vec![true; (w * h) as usize],
            };
            let g = build_graph(&m);
            assert_partition(&m, &g);
            assert_eq!(g.nodes.len(), 1);
            assert_eq!(g.nodes[0].kind, NodeKind::Isolated);
        }
    }

    #[test]
    fn two_pixels_and_direct_contacts() {
        let g = build_graph(&mask_from(&["##"]));
        assert_eq!(count_kind(&g, NodeKind::End), 2);
        assert_eq!(g.edges.len(), 1);
        assert_eq!(g.edges[0].path.len(), 2);
        assert_eq!(g.edge_length(0), 1.0);
        // A small plus: a five-pixel junction cluster touching four end pixels directly.
        let m = mask_from(&["..#..", "..#..", "#####", "..#..", "..#.."]);
        let g = build_graph(&m);
        assert_partition(&m, &g);
        assert_eq!(count_kind(&g, NodeKind::Junction), 1);
        assert_eq!(count_kind(&g, NodeKind::End), 4);
        let j = g
            .nodes
            .iter()
            .position(|n| n.kind == NodeKind::Junction)
            .unwrap();
        assert_eq!(g.degree(j), 4);
        assert_eq!(g.edges_at(j), vec![0, 1, 2, 3]);
    }

    #[test]
    fn chain_touching_two_pixels_of_a_cluster_is_traced_once() {
        // Junction pixels (2,1) and (3,1) are adjacent; the branches leave in four directions.
        let m = mask_from(&[
            "#.....#", //
            ".#...#.", //
            "..###..", //
            ".#...#.", //
            "#.....#", //
        ]);
        let g = build_graph(&m);
        assert_partition(&m, &g);
        let ends = count_kind(&g, NodeKind::End);
        assert_eq!(ends, 4);
        assert_eq!(g.edges.len(), 4 + count_kind(&g, NodeKind::Junction) - 1);
        for (i, e) in g.edges.iter().enumerate() {
            for f in &g.edges[i + 1..] {
                assert!(e.path != f.path, "duplicate edge");
            }
        }
    }

    #[test]
    fn triangle_artefact_is_absorbed_into_the_junction() {
        // A diagonal line ending in a three-pixel triangle at (1,1), (2,1), (1,2).
        let m = mask_from(&[
            "#...", //
            ".##.", //
            ".#..", //
            "....", //
        ]);
        let g = build_graph(&m);
        assert_partition(&m, &g);
        assert_eq!(g.edges.len(), 1);
        assert_eq!(count_kind(&g, NodeKind::End), 2);
        assert!(g.edges.iter().all(|e| e.a != e.b));
    }

    #[test]
    fn thick_horizontal_line() {
        let mut m = Mask::new(80, 21);
        // Five pixels thick (rows 8..=12), round caps.
        draw_segment(&mut m, (10.0, 10.5), (70.0, 10.5), 2.5);
        let (skel, g) = graph_of(&m);
        let xs: Vec<u32> = g
            .nodes
            .iter()
            .flat_map(|n| n.pixels.iter().map(|p| p.0))
            .collect();
        assert!(skel.count() >= 48, "skeleton pixels {}", skel.count());
        assert_eq!(count_kind(&g, NodeKind::End), 2, "{:?}", g.nodes);
        assert_eq!(g.nodes.len(), 2);
        assert_eq!(g.edges.len(), 1);
        assert!(xs.iter().max().unwrap() - xs.iter().min().unwrap() >= 48);
        assert!(g.edge_length(0) >= 0.8 * 60.0 - 1.0);
        let (g2, removed) = pruned(g.clone(), 2.5);
        assert_eq!(removed, 0);
        assert_eq!(g2, g);
    }

    #[test]
    fn ring_is_one_loop() {
        let mut m = Mask::new(40, 40);
        draw_ring(&mut m, (20.0, 20.0), 9.0, 13.0);
        let (_, g) = graph_of(&m);
        assert_eq!(g.nodes.len(), 1);
        assert_eq!(g.nodes[0].kind, NodeKind::LoopAnchor);
        assert_eq!(g.edges.len(), 1);
        let e = &g.edges[0];
        assert_eq!((e.a, e.b), (0, 0));
        assert_eq!(e.path.first(), e.path.last());
        assert_eq!(g.degree(0), 2);
        let len = g.edge_length(0);
        assert!(
            (len - 2.0 * std::f64::consts::PI * 11.0).abs() < 10.0,
            "length {len}"
        );
        let (g2, removed) = pruned(g.clone(), 2.0);
        assert_eq!((removed, g2), (0, g));
    }

    #[test]
    fn t_shape() {
        let mut m = Mask::new(60, 60);
        draw_segment(&mut m, (5.0, 10.5), (55.0, 10.5), 2.5);
        draw_segment(&mut m, (30.5, 10.5), (30.5, 55.0), 2.5);
        let (_, g) = graph_of(&m);
        let (g, _) = pruned(g, 2.5);
        assert_eq!(count_kind(&g, NodeKind::Junction), 1, "{:?}", g.nodes);
        assert_eq!(count_kind(&g, NodeKind::End), 3);
        assert_eq!(g.edges.len(), 3);
        let j = g
            .nodes
            .iter()
            .position(|n| n.kind == NodeKind::Junction)
            .unwrap();
        assert_eq!(g.degree(j), 3);
        assert!(g.nodes[j].pos.distance(Point::new(30.5, 10.5)) < 3.0);
    }

    #[test]
    fn plus_is_one_four_way_junction() {
        let mut m = Mask::new(61, 61);
        draw_segment(&mut m, (5.0, 30.5), (56.0, 30.5), 2.5);
        draw_segment(&mut m, (30.5, 5.0), (30.5, 56.0), 2.5);
        let (_, g) = graph_of(&m);
        let (g, _) = pruned(g, 2.5);
        assert_eq!(count_kind(&g, NodeKind::Junction), 1, "{:?}", g.nodes);
        assert_eq!(count_kind(&g, NodeKind::End), 4);
        assert_eq!(g.edges.len(), 4);
        let j = g
            .nodes
            .iter()
            .position(|n| n.kind == NodeKind::Junction)
            .unwrap();
        assert_eq!(g.degree(j), 4);
    }

    #[test]
    fn x_crossing_has_four_branch_ends() {
        let mut m = Mask::new(60, 60);
        draw_segment(&mut m, (5.0, 5.0), (55.0, 55.0), 3.0);
        draw_segment(&mut m, (55.0, 5.0), (5.0, 55.0), 3.0);
        let (_, g) = graph_of(&m);
        let (g, _) = pruned(g, 3.0);
        assert_eq!(count_kind(&g, NodeKind::End), 4, "{:?}", g.nodes);
        assert_eq!(junction_branch_ends(&g), 4);
        let junctions = count_kind(&g, NodeKind::Junction);
        assert!(junctions == 1 || junctions == 2, "{junctions} junctions");
        for (n, node) in g.nodes.iter().enumerate() {
            if node.kind == NodeKind::Junction {
                assert_eq!(g.degree(n), if junctions == 1 { 4 } else { 3 });
                assert!(node.pos.distance(Point::new(30.0, 30.0)) < 4.0);
            }
        }
    }

    #[test]
    fn shallow_x_crossing_has_two_three_way_junctions() {
        let mut m = Mask::new(100, 60);
        draw_segment(&mut m, (5.0, 15.0), (95.0, 45.0), 3.0);
        draw_segment(&mut m, (5.0, 45.0), (95.0, 15.0), 3.0);
        let (_, g) = graph_of(&m);
        let (g, _) = pruned(g, 3.0);
        assert_eq!(count_kind(&g, NodeKind::End), 4);
        assert_eq!(count_kind(&g, NodeKind::Junction), 2, "{:?}", g.nodes);
        assert_eq!(junction_branch_ends(&g), 4);
        assert_eq!(g.edges.len(), 5);
        let bridge: Vec<usize> = (0..g.edges.len())
            .filter(|&e| {
                let e = &g.edges[e];
                g.nodes[e.a].kind == NodeKind::Junction && g.nodes[e.b].kind == NodeKind::Junction
            })
            .collect();
        assert_eq!(bridge.len(), 1);
        assert!(g.edge_length(bridge[0]) < 20.0);
        for (n, node) in g.nodes.iter().enumerate() {
            if node.kind == NodeKind::Junction {
                assert_eq!(g.degree(n), 3);
            }
        }
    }

    #[test]
    fn dots() {
        // A single pixel is an isolated node.
        let (_, g) = graph_of(&mask_from(&["...", ".#.", "..."]));
        assert_eq!(g.nodes.len(), 1);
        assert_eq!(g.nodes[0].kind, NodeKind::Isolated);
        assert!(g.edges.is_empty());
        // A 3x3 dot thins to a three-pixel stub: a tiny edge between two ends, not an
        // isolated node.
        let mut m = Mask::new(9, 9);
        draw_rect(&mut m, 3, 3, 6, 6);
        let (skel, g) = graph_of(&m);
        assert_eq!(skel.count(), 3);
        assert_eq!(count_kind(&g, NodeKind::End), 2);
        assert_eq!(g.edges.len(), 1);
        assert!(g.edge_length(0) < 3.0);
        // Pruning never removes such a whole tiny stroke.
        let (g2, removed) = pruned(g.clone(), 10.0);
        assert_eq!((removed, g2), (0, g));
    }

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

    fn node(x: f64, y: f64, kind: NodeKind) -> Node {
        Node {
            pos: Point::new(x, y),
            pixels: Vec::new(),
            kind,
        }
    }

    #[test]
    fn merge_joins_paths_with_any_orientation() {
        let p = |x: f64| Point::new(x, 0.0);
        for (flip1, flip2) in [(false, false), (false, true), (true, false), (true, true)] {
            let mut e1 = Edge {
                a: 0,
                b: 1,
                path: vec![p(0.0), p(1.0), p(2.0)],
            };
            let mut e2 = Edge {
                a: 1,
                b: 2,
                path: vec![p(2.0), p(3.0), p(4.0)],
            };
            if flip1 {
                std::mem::swap(&mut e1.a, &mut e1.b);
                e1.path.reverse();
            }
            if flip2 {
                std::mem::swap(&mut e2.a, &mut e2.b);
                e2.path.reverse();
            }
            let mut g = SkeletonGraph {
                width: 5,
                height: 1,
                nodes: vec![
                    node(0.0, 0.0, NodeKind::End),
                    node(2.0, 0.0, NodeKind::Junction),
                    node(4.0, 0.0, NodeKind::End),
                ],
                edges: vec![e1, e2],
            };
            merge_degree_two(&mut g);
            assert_eq!(g.nodes.len(), 2);
            assert_eq!(g.edges.len(), 1);
            assert_consistent(&g);
            let xs: Vec<f64> = g.edges[0].path.iter().map(|q| q.x).collect();
            if xs[0] == 0.0 {
                assert_eq!(xs, vec![0.0, 1.0, 2.0, 3.0, 4.0]);
            } else {
                assert_eq!(xs, vec![4.0, 3.0, 2.0, 1.0, 0.0]);
            }
            // The first edge's direction is kept.
            assert_eq!(xs[0] == 4.0, flip1);
        }
    }

    #[test]
    fn merge_closes_loops() {
        // Two edges between the same two pass-through nodes: one loop on a loop anchor.
        let p = |x: f64, y: f64| Point::new(x, y);
        let mut g = SkeletonGraph {
            width: 3,
            height: 3,
            nodes: vec![
                node(0.0, 0.0, NodeKind::Junction),
                node(2.0, 2.0, NodeKind::Junction),
            ],
            edges: vec![
                Edge {
                    a: 0,
                    b: 1,
                    path: vec![p(0.0, 0.0), p(2.0, 0.0), p(2.0, 2.0)],
                },
                Edge {
                    a: 0,
                    b: 1,
                    path: vec![p(0.0, 0.0), p(0.0, 2.0), p(2.0, 2.0)],
                },
            ],
        };
        merge_degree_two(&mut g);
        assert_eq!(g.nodes.len(), 1);
        assert_eq!(g.nodes[0].kind, NodeKind::LoopAnchor);
        assert_eq!(g.edges.len(), 1);
        assert_eq!((g.edges[0].a, g.edges[0].b), (0, 0));
        assert_eq!(g.edges[0].path.len(), 5);
        assert_eq!(g.edges[0].path.first(), g.edges[0].path.last());
        assert_consistent(&g);
        // Isolated nodes and edges to missing nodes.
        let mut g = SkeletonGraph {
            width: 1,
            height: 1,
            nodes: vec![node(0.5, 0.5, NodeKind::Isolated)],
            edges: vec![Edge {
                a: 0,
                b: 9,
                path: Vec::new(),
            }],
        };
        merge_degree_two(&mut g);
        assert_eq!(g.nodes.len(), 1);
        assert!(g.edges.is_empty());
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
