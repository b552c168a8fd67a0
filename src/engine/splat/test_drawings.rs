//! Drawings the unit tests of the splat modules share (tests only).

use crate::engine::stroke::{Drawing, Stroke};
use kurbo::Point;

/// Two open one-segment strokes (width parameters 3 and 2) on a 96×64 canvas.
pub(super) fn two_strokes() -> Drawing {
    let mut d = Drawing::new(96, 64);
    let pts = |v: &[(f64, f64)]| v.iter().map(|&(x, y)| Point::new(x, y)).collect();
    d.push(Stroke::new(
        0,
        pts(&[(8., 10.), (30., 4.), (60., 30.), (88., 12.)]),
        3.0,
    ));
    d.push(Stroke::new(
        0,
        pts(&[(10., 50.), (30., 56.), (50., 40.), (80., 52.)]),
        2.0,
    ));
    d
}
