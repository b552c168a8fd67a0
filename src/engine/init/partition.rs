//! Junction resolution and partition of the skeleton graph into strokes (paper section 3.1).
//!
//! Junction clusters that thinning split into several nodes joined by short edges are
//! contracted into one node first. Every edge end at a junction then gets a direction (the
//! skeleton a few pixels away from the junction blob) and, for each pair of ends, the
//! geometric affinity of eq. 3 with the learned terms replaced by geometric cues: direction
//! continuity (a straight continuation scores 1), width continuity and darkness continuity.
//! Pairs are accepted greedily, best first, while their affinity is at least `tau`; at a
//! degree-3 junction that keeps the straightest continuation and ends the third branch there,
//! as the paper prescribes. The accepted passages link edges into chains; each chain is a path
//! or a cycle, so it is already an Eulerian walk of its part and becomes one stroke. (The
//! paper partitions with Louvain and then pairs odd vertices; with one pairing decision per
//! junction the parts are simple chains and Louvain has nothing left to decide.)
//!
//! Learned cues (eqs. 1-3, [`super::learned`]), when the [`Cues`] carry maps, score each pair
//! with the silhouette between the first `k_hops` px of the two branches past the junction
//! blob: a pair whose learned affinity is below `tau` is no passage, and the rest are ranked by
//! the geometric affinity times `min(1, 2 A)`, so a neutral learned score (A = 1/2) leaves the
//! geometric decision as it is.
//!
//! Limits: pairing is greedy per junction, not a global optimum; a junction whose branches
//! all meet at sharp angles (below `tau`) ends every branch there.

use super::graph::{NodeKind, SkeletonGraph};
use super::learned::{self, LearnedMaps};
use kurbo::{Point, Vec2};

/// Options of the partition.
#[derive(Clone, Debug)]
pub struct PartitionOptions {
    /// Smallest affinity of a passage through a junction (paper τ).
    pub tau: f64,
    /// Junction nodes closer than this many local half-widths are one junction.
    pub merge_junctions_within: f64,
    /// Weight of direction continuity in the affinity (the rest is split between width and
    /// darkness continuity).
    pub direction_weight: f64,
    /// Weight of the depth cue in the learned affinity (paper λz).
    pub lambda_z: f64,
    /// Weight of the feature cue in the learned affinity (paper λf).
    pub lambda_f: f64,
    /// Size k of the neighbourhoods on either side of a junction, in skeleton pixels (hops).
    pub k_hops: usize,
}

impl Default for PartitionOptions {
    fn default() -> Self {
        PartitionOptions {
            tau: 0.2,
            merge_junctions_within: 2.0,
            direction_weight: 0.8,
            lambda_z: 0.7,
            lambda_f: 0.3,
            k_hops: 16,
        }
    }
}

/// One stroke's centerline as found in the skeleton: ordered points, closed or not.
#[derive(Clone, Debug, PartialEq)]
pub struct StrokePath {
    pub points: Vec<Point>,
    pub closed: bool,
}

/// What the partition needs to know about the image around the skeleton.
pub trait Cues {
    /// Local half-width of the ink at a point, in px.
    fn half_width(&self, p: Point) -> f64;
    /// Local darkness in [0, 1] (1 = ink level) at a point.
    fn darkness(&self, p: Point) -> f64;
    /// Learned maps (depth, features) of the image, when models were run.
    fn learned(&self) -> Option<&LearnedMaps> {
        None
    }
}

/// The k-hop neighbourhood of a branch: its skeleton points from arc distance `skip` (capped at
/// 30 % of the branch, as the other cues) on, at most `k` of them.
fn neighbourhood(path: &[Point], skip: f64, k: usize) -> Vec<Point> {
    let total: f64 = path.windows(2).map(|w| (w[1] - w[0]).hypot()).sum();
    let skip = skip.min(total * 0.3);
    let mut acc = 0.0;
    let mut out = Vec::new();
    for (i, p) in path.iter().enumerate() {
        if i > 0 {
            acc += (path[i] - path[i - 1]).hypot();
        }
        if acc >= skip {
            out.push(*p);
            if out.len() >= k {
                break;
            }
        }
    }
    out
}

/// An edge end at a node: edge index and whether it is the edge's `a` end.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct End {
    edge: usize,
    at_a: bool,
}

/// Path of edge `e` oriented to start at the given end.
fn oriented(g: &SkeletonGraph, end: End) -> Vec<Point> {
    let mut p = g.edges[end.edge].path.clone();
    if !end.at_a {
        p.reverse();
    }
    p
}

/// Unit direction leaving the node along an edge end, measured between the points at arc
/// distances `skip` and `skip + span` from the node (so the junction blob does not bend it).
fn leaving_direction(path: &[Point], skip: f64, span: f64) -> Option<Vec2> {
    let at = |dist: f64| -> Point {
        let mut acc = 0.0;
        for w in path.windows(2) {
            let l = (w[1] - w[0]).hypot();
            if acc + l >= dist && l > 0.0 {
                return w[0] + (w[1] - w[0]) * ((dist - acc) / l);
            }
            acc += l;
        }
        *path.last().unwrap_or(&Point::ORIGIN)
    };
    let total: f64 = path.windows(2).map(|w| (w[1] - w[0]).hypot()).sum();
    if total <= 0.0 {
        return None;
    }
    let s0 = skip.min(total * 0.3);
    let s1 = (skip + span).min(total);
    let d = at(s1) - at(s0);
    let l = d.hypot();
    (l > 1e-9).then(|| d / l)
}

/// Median of `f` sampled along a path, ignoring the first and last `skip` px.
fn path_median(path: &[Point], skip: f64, f: impl Fn(Point) -> f64) -> f64 {
    let total: f64 = path.windows(2).map(|w| (w[1] - w[0]).hypot()).sum();
    let mut acc = 0.0;
    let mut v: Vec<f64> = Vec::new();
    for (i, p) in path.iter().enumerate() {
        if i > 0 {
            acc += (path[i] - path[i - 1]).hypot();
        }
        if acc >= skip.min(total * 0.3) && acc <= total - skip.min(total * 0.3) {
            v.push(f(*p));
        }
    }
    if v.is_empty() {
        v = path.iter().map(|&p| f(p)).collect();
    }
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Contracts edges between two junction nodes that are shorter than `within` local
/// half-widths: thinning splits an X crossing into two junctions joined by a short edge.
fn merge_close_junctions(g: &mut SkeletonGraph, cues: &dyn Cues, within: f64) {
    loop {
        let mut target = None;
        for (ei, e) in g.edges.iter().enumerate() {
            if e.a == e.b {
                continue;
            }
            let (ka, kb) = (&g.nodes[e.a].kind, &g.nodes[e.b].kind);
            if !matches!(ka, NodeKind::Junction) || !matches!(kb, NodeKind::Junction) {
                continue;
            }
            let len = g.edge_length(ei);
            let hw = cues
                .half_width(g.nodes[e.a].pos)
                .max(cues.half_width(g.nodes[e.b].pos))
                .max(1.0);
            if len <= within * hw {
                target = Some(ei);
                break;
            }
        }
        let Some(ei) = target else { break };
        let (a, b) = (g.edges[ei].a, g.edges[ei].b);
        let mid = g.nodes[a].pos.midpoint(g.nodes[b].pos);
        g.edges.remove(ei);
        // Re-attach b's edges to a; the new node sits between the two.
        for e in g.edges.iter_mut() {
            if e.a == b {
                e.a = a;
                if let Some(p) = e.path.first_mut() {
                    *p = mid;
                }
            } else if e.a == a {
                if let Some(p) = e.path.first_mut() {
                    *p = mid;
                }
            }
            if e.b == b {
                e.b = a;
                if let Some(p) = e.path.last_mut() {
                    *p = mid;
                }
            } else if e.b == a {
                if let Some(p) = e.path.last_mut() {
                    *p = mid;
                }
            }
        }
        let moved = std::mem::take(&mut g.nodes[b].pixels);
        g.nodes[a].pixels.extend(moved);
        g.nodes[a].pos = mid;
        // Node b is now unused (no edges); mark it so it yields nothing.
        g.nodes[b].kind = NodeKind::Junction;
    }
}

/// Splits the skeleton graph into stroke paths. See the module doc.
pub fn partition(
    graph: &SkeletonGraph,
    cues: &dyn Cues,
    opts: &PartitionOptions,
) -> Vec<StrokePath> {
    let mut g = graph.clone();
    merge_close_junctions(&mut g, cues, opts.merge_junctions_within);
    let n_edges = g.edges.len();
    // Ends at each node.
    let mut ends_at: Vec<Vec<End>> = vec![Vec::new(); g.nodes.len()];
    for (ei, e) in g.edges.iter().enumerate() {
        ends_at[e.a].push(End {
            edge: ei,
            at_a: true,
        });
        ends_at[e.b].push(End {
            edge: ei,
            at_a: false,
        });
    }
    // partner[end] = the end it continues into through the node.
    let key = |e: End| 2 * e.edge + usize::from(!e.at_a);
    let mut partner: Vec<Option<End>> = vec![None; 2 * n_edges];
    for (ni, ends) in ends_at.iter().enumerate() {
        if ends.len() < 2 {
            continue;
        }
        let node = &g.nodes[ni];
        let hw = cues.half_width(node.pos).max(0.5);
        let skip = (1.5 * hw).max(1.5);
        let span = (2.0 * hw).max(3.0);
        let maps = cues.learned();
        let mut hoods: Vec<Vec<Point>> = Vec::new();
        let info: Vec<(End, Option<Vec2>, f64, f64)> = ends
            .iter()
            .map(|&end| {
                let p = oriented(&g, end);
                let dir = leaving_direction(&p, skip, span);
                let w = path_median(&p, skip, |q| cues.half_width(q));
                let k = path_median(&p, skip, |q| cues.darkness(q));
                if maps.is_some() {
                    hoods.push(neighbourhood(&p, skip, opts.k_hops.max(1)));
                }
                (end, dir, w, k)
            })
            .collect();
        if ends.len() == 2 && !matches!(node.kind, NodeKind::Junction) {
            // A degree-2 node left over (e.g. a loop anchor with one edge): pass straight on.
            partner[key(ends[0])] = Some(ends[1]);
            partner[key(ends[1])] = Some(ends[0]);
            continue;
        }
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for i in 0..info.len() {
            for j in i + 1..info.len() {
                let (_, di, wi, ki) = info[i];
                let (_, dj, wj, kj) = info[j];
                let (Some(di), Some(dj)) = (di, dj) else {
                    continue;
                };
                // Straight through: the two leaving directions are opposite.
                let straight = ((1.0 - di.dot(dj)) / 2.0).clamp(0.0, 1.0);
                // Continuity scores in [0, 1].
                let width = if wi.max(wj) > 0.0 {
                    wi.min(wj) / wi.max(wj)
                } else {
                    1.0
                };
                let dark = 1.0 - (ki - kj).abs().min(1.0);
                let rest = (1.0 - opts.direction_weight) / 2.0;
                // A passage must first of all be straight-ish: a sharp turn at a junction
                // (straight < 0.5, i.e. more than 90°) is never a continuation.
                let a = if straight < 0.5 {
                    0.0
                } else {
                    opts.direction_weight * (2.0 * straight - 1.0) + rest * width + rest * dark
                };
                if a < opts.tau {
                    continue;
                }
                let a = match maps.and_then(|m| {
                    learned::pair_affinity(m, &hoods[i], &hoods[j], opts.lambda_z, opts.lambda_f)
                }) {
                    Some(l) if l < opts.tau => continue,
                    Some(l) => a * (2.0 * l).min(1.0),
                    None => a,
                };
                pairs.push((a, i, j));
            }
        }
        pairs.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
        let mut used = vec![false; info.len()];
        for (_, i, j) in pairs {
            if used[i] || used[j] {
                continue;
            }
            let (ei, ej) = (info[i].0, info[j].0);
            if ei.edge == ej.edge {
                // A self-loop passing through its own anchor.
                partner[key(ei)] = Some(ej);
                partner[key(ej)] = Some(ei);
            } else {
                partner[key(ei)] = Some(ej);
                partner[key(ej)] = Some(ei);
            }
            used[i] = true;
            used[j] = true;
        }
    }
    // Walk chains: start from ends without a partner (path starts), then leftover cycles.
    let mut visited = vec![false; n_edges];
    let mut out = Vec::new();
    let walk = |start: End, visited: &mut Vec<bool>| -> (Vec<Point>, bool) {
        let mut pts: Vec<Point> = Vec::new();
        let mut cur = start;
        loop {
            visited[cur.edge] = true;
            let p = oriented(&g, cur);
            if pts.is_empty() {
                pts.extend(p);
            } else {
                pts.extend(p.into_iter().skip(1));
            }
            // The far end of this edge, and what it continues into.
            let far = End {
                edge: cur.edge,
                at_a: !cur.at_a,
            };
            match partner[key(far)] {
                Some(next) if !visited[next.edge] => cur = next,
                Some(next) if next == start => return (pts, true),
                _ => return (pts, false),
            }
        }
    };
    let mut starts: Vec<End> = Vec::new();
    for ei in 0..n_edges {
        for at_a in [true, false] {
            let end = End { edge: ei, at_a };
            if partner[key(end)].is_none() {
                starts.push(end);
            }
        }
    }
    for start in starts {
        if visited[start.edge] {
            continue;
        }
        let (points, _) = walk(start, &mut visited);
        out.push(StrokePath {
            points,
            closed: false,
        });
    }
    for ei in 0..n_edges {
        if visited[ei] {
            continue;
        }
        let (mut points, closed) = walk(
            End {
                edge: ei,
                at_a: true,
            },
            &mut visited,
        );
        if closed {
            if let Some(&f) = points.first() {
                if let Some(l) = points.last_mut() {
                    *l = f;
                }
            }
        }
        out.push(StrokePath { points, closed });
    }
    // Isolated nodes are dots.
    for (ni, node) in g.nodes.iter().enumerate() {
        if matches!(node.kind, NodeKind::Isolated) && ends_at[ni].is_empty() {
            out.push(StrokePath {
                points: vec![node.pos],
                closed: false,
            });
        }
    }
    out
}
