//! Building the skeleton graph from a one-pixel skeleton mask.
//!
//! Owns [`build_graph`] and its pixel-level helpers (the mask's ink neighbourhoods, chain
//! tracing).
//!
//! Algorithm: every skeleton pixel with exactly two skeleton 8-neighbours is a *chain* pixel;
//! the others are *node* pixels (one neighbour: end, none: isolated, three or more: junction,
//! with 8-adjacent junction pixels flood-filled into one node at the mean of their centres).
//! Nodes are numbered in raster order of their first pixel; each chain is traced once, from
//! the lower-numbered node, and becomes an edge whose path runs from node `a`'s position
//! through the chain's pixel centres to node `b`'s position; two node pixels that touch give an
//! edge without interior. A chain that leaves a junction and returns to it with every pixel
//! touching the cluster is absorbed into the cluster. Components made only of chain pixels
//! become a loop anchor (their first raster pixel) with one self-loop edge. Finally junction
//! clusters left with no edge become isolated nodes and those with one edge ends.
//!
//! Limits: positions are pixel centres; a mask that is not one pixel wide is accepted but gives
//! large junction clusters; a buffer shorter than `width * height` reads as background.

use super::{Edge, Node, NodeKind, SkeletonGraph, NO_NODE};
use crate::engine::init::skeleton::NEIGHBOURS;
use crate::engine::init::Mask;
use kurbo::Point;

/// Offset from a pixel's integer corner to its centre: pixel (i, j) is centred at
/// (i + 0.5, j + 0.5).
pub(super) const PIXEL_CENTRE: f64 = 0.5;
/// Skeleton neighbours of a chain pixel.
const CHAIN_DEGREE: u8 = 2;
/// Skeleton neighbours of an end pixel.
const END_DEGREE: u8 = 1;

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

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::*;
    use crate::engine::init::skeleton::test_support::{draw_rect, draw_ring, draw_segment};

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
}
