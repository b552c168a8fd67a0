//! Dissolving the pass-through nodes of the skeleton graph: a line end or junction with
//! exactly two edge ends only continues a line.
//!
//! Owns [`merge_degree_two`].
//!
//! Algorithm: in node order, each such node joins its two edges into the lower-numbered one
//! (whose direction is kept; the other's path is oriented to continue it, the shared point not
//! repeated); a node whose two ends belong to one self-loop becomes a loop anchor instead. The
//! dissolved nodes and joined edges are then compacted away.
//!
//! Limits: loop anchors and isolated nodes are left alone; a dissolved node survives only as
//! its position inside the joined path; indices are renumbered.

use super::{compact, Edge, NodeKind, SkeletonGraph, NO_NODE};

/// Edge ends at a node that [`merge_degree_two`] dissolves.
const PASS_THROUGH_DEGREE: usize = 2;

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

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::super::Node;
    use super::*;
    use kurbo::Point;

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
}
