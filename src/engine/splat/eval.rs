//! Evaluating a laid-out sample (paper eqs. 5-7): what the rows of a sample share
//! ([`SampleEval`]: frame, band extent, scale, mass coefficient) and each row's Gaussian, with
//! everything the adjoint needs to pull that row back ([`GaussEval`]).
//!
//! Owns: [`eval_sample`] and [`eval_row`]; the curvature factor's range ([`F_MIN`],
//! [`F_MAX`]) is the cross-section's ([`super::profile`]).
//!
//! Algorithm: a body sample's frame is `B`, the unit tangent and the curvature
//! `κ = B'×B''/|B'|³` at its Bézier parameter; a cap sample sits `u` px beyond its end along
//! the end tangent, with no curvature. The band extent is the calibrated `a(w(T))`
//! ([`profile::BandCalibration`]), on caps the half chord `sqrt(a² - u²)`. Row `r` sits at
//! `origin + y·n` ([`profile::row_geom`]) with the band's scale (`σ_a / ρ`); its opacity is
//! the texture value times `1 - exp(-m)`, `m = mc·h·f`, where the curvature factor
//! `f = 1 - yκ` is how much longer than the centerline the row's cell is, so the ink density
//! stays uniform around bends. Where a sample's rows are evenly spaced and no `f` is clamped,
//! their `exp(-m)` is a geometric progression ([`SampleEval::ext_prog`]).
//!
//! Limits: `f` is clamped to [[`F_MIN`], [`F_MAX`]] (no gradient there); where `|B'|` vanishes
//! the frame takes the stroke's start tangent and no curvature.

use super::frame::{end_tangent, eval_segment, unit};
use super::gaussian::Gaussian;
use super::layout::{Sample, SampleKind};
use super::profile::{self, Band, BandCalibration, ALPHA_MAX, F_MAX, F_MIN};
use super::texture::{sample_texture_at, SampleTex, TexSample};
use crate::engine::stroke::{Drawing, Stroke};
use kurbo::Vec2;

/// Everything one Gaussian's value depends on, computed once for forward and adjoint.
pub(super) struct GaussEval {
    pub(super) g: Gaussian,
    pub(super) normal: Vec2,
    pub(super) curvature: f64,
    pub(super) y: f64,
    /// `dy/da`, `dh/da` and `ds/da` of the row's offset, cell height and texture coordinate.
    pub(super) dy_da: f64,
    pub(super) dh_da: f64,
    pub(super) ds_da: f64,
    pub(super) f: f64,
    pub(super) f_clamped: bool,
    pub(super) tex: TexSample,
    /// Opacity before the clamp at ALPHA_MAX.
    pub(super) o_raw: f64,
    /// Sigma at density 1, and its derivative in `a`.
    pub(super) sig_a: f64,
    pub(super) dsig_da: f64,
    /// Mass per unit row pitch (`m = m1 · h`), and `exp(-m)`.
    pub(super) m1: f64,
    pub(super) ext: f64,
    pub(super) h: f64,
}

/// What every row of one sample shares: frame, band extent, scale, mass coefficient.
#[derive(Clone, Copy, Debug)]
pub(super) struct SampleEval {
    /// Point the rows are offset from (B, or B + u·e on caps).
    pub(super) origin: Vec2,
    pub(super) normal: Vec2,
    pub(super) curvature: f64,
    /// First and second derivative of the Bézier at the sample (body samples).
    pub(super) d1: Vec2,
    pub(super) d2: Vec2,
    pub(super) a: f64,
    pub(super) da_dw: f64,
    pub(super) sig_a: f64,
    pub(super) dsig_da: f64,
    /// `mass_coeff(pitch, σ_a) · ρ²` (the interior coefficient on interior samples).
    pub(super) mc: f64,
    /// `exp(-m)` of row `r` as `e0 · q^r`, where the rows are evenly spaced with one cell
    /// height and none has a clamped curvature factor (full and interior bands): the mass
    /// `m = mc · h · (1 - y κ)` is then affine in `r`, and one sample needs two exponentials
    /// instead of one per row (an `exp` per row is a large share of the expansion's and the
    /// adjoint's arithmetic).
    pub(super) ext_prog: Option<(f64, f64)>,
}

/// Forward computation shared by the rows of sample `smp`.
pub(super) fn eval_sample(drawing: &Drawing, smp: &Sample) -> SampleEval {
    let stroke = &drawing.strokes[smp.stroke];
    let cal = BandCalibration::get();
    let rho = drawing.density;
    let (origin, tangent, curvature, d1, d2) = match smp.kind {
        SampleKind::Body { segment, t } => {
            let (b, d1, d2) = eval_segment(&stroke.points, segment, t);
            let (tan, kappa) = match unit(d1) {
                Some(u) => (u, d1.cross(d2) / d1.hypot().powi(3)),
                None => (
                    end_tangent(&stroke.points, false).map_or(Vec2::new(1.0, 0.0), |e| e.0),
                    0.0,
                ),
            };
            (b, tan, kappa, d1, d2)
        }
        SampleKind::Cap { at_end, u } => {
            let n = stroke.points.len();
            let p = if at_end {
                stroke.points[n - 1]
            } else {
                stroke.points[0]
            };
            let tan = end_tangent(&stroke.points, at_end).map_or(Vec2::new(1.0, 0.0), |e| e.0);
            let out = if at_end { tan } else { -tan };
            (p.to_vec2() + out * u, tan, 0.0, Vec2::ZERO, Vec2::ZERO)
        }
    };
    let w = stroke.half_width(smp.t_norm);
    let (a_w, da_dw_w) = cal.extent(w);
    // Caps: a half disc of the calibrated radius, so its blurred rim lands where the
    // stroke's edges do.
    let (a, da_dw) = match smp.kind {
        SampleKind::Body { .. } => (a_w, da_dw_w),
        SampleKind::Cap { u, .. } => {
            let c = (a_w * a_w - u * u).max(0.0).sqrt();
            if c > 1e-9 {
                (c, a_w / c * da_dw_w)
            } else {
                (0.0, 0.0)
            }
        }
    };
    let (sig_a, dsig_da, mc) = match smp.band {
        Band::Full | Band::Edge => {
            let (sig, dsig) = profile::sigma_for(a);
            (sig, dsig, profile::mass_coeff(smp.cell, sig))
        }
        Band::Interior => (
            profile::INTERIOR_SIGMA,
            0.0,
            profile::interior_mass_coeff(smp.cell),
        ),
    };
    let mc = mc * rho * rho;
    let ext_prog = ext_progression(smp, a, curvature, mc);
    SampleEval {
        origin,
        normal: Vec2::new(-tangent.y, tangent.x),
        curvature,
        d1,
        d2,
        a,
        da_dw,
        sig_a,
        dsig_da,
        mc,
        ext_prog,
    }
}

/// [`SampleEval::ext_prog`] of a sample of band extent `a`, or `None` where the rows are not
/// one arithmetic progression (edge bands) or a row's curvature factor is clamped.
fn ext_progression(smp: &Sample, a: f64, curvature: f64, mc: f64) -> Option<(f64, f64)> {
    if smp.band == Band::Edge || smp.rows == 0 {
        return None;
    }
    // Full and interior rows (`profile::row_geom`) are evenly spaced, one cell height `h`
    // apart, all with that cell height.
    let first = profile::row_geom(smp.band, a, 0, smp.rows);
    let last = profile::row_geom(smp.band, a, smp.rows - 1, smp.rows);
    if first.h <= 0.0 {
        return None;
    }
    let inside = |y: f64| (F_MIN..=F_MAX).contains(&(1.0 - y * curvature));
    if !(inside(first.y) && inside(last.y)) {
        return None;
    }
    let h = first.h;
    let e0 = (-mc * h * (1.0 - first.y * curvature)).exp();
    let q = (mc * h * curvature * h).exp();
    Some((e0, q))
}

/// Row `r` of a sample.
pub(super) fn eval_row(
    se: &SampleEval,
    tex: &SampleTex,
    stroke: &Stroke,
    opacity: &[f64],
    smp: &Sample,
    rho: f64,
    r: usize,
) -> GaussEval {
    let geom = profile::row_geom(smp.band, se.a, r, smp.rows);
    let (y, s, h) = (geom.y, geom.s, geom.h);
    let f_raw = 1.0 - y * se.curvature;
    let f = f_raw.clamp(F_MIN, F_MAX);
    // Curvature awareness (the intent of eq. 7): the cell at offset y is f times as long as on
    // the centerline, so its Gaussian carries f times the mass. We put that in the opacity,
    // not in sigma: a larger sigma on the outer side of a bend moves the blurred edge outwards
    // (the calibration test sees it on tight bends of wide strokes) and a smaller one on the
    // inner side aliases. The along pitch is shortened on bends instead (see
    // `stroke_samples`), so the outer rows stay dense.
    let tex = match *tex {
        SampleTex::Shared(t) => t,
        SampleTex::Along(along) => sample_texture_at(&stroke.texture, opacity, along, s),
    };
    let m1 = se.mc * f;
    let ext = match se.ext_prog {
        Some((e0, q)) => e0 * q.powi(r as i32),
        None => (-m1 * h).exp(),
    };
    let o_raw = tex.value * (1.0 - ext);
    let center = se.origin + se.normal * y;
    GaussEval {
        g: Gaussian {
            x: center.x,
            y: center.y,
            sigma: se.sig_a / rho,
            opacity: o_raw.min(ALPHA_MAX),
        },
        normal: se.normal,
        curvature: se.curvature,
        y,
        dy_da: geom.dy_da,
        dh_da: geom.dh_da,
        ds_da: geom.ds_da,
        f,
        f_clamped: f != f_raw,
        tex,
        o_raw,
        sig_a: se.sig_a,
        dsig_da: se.dsig_da,
        m1,
        ext,
        h,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::splat::expand;
    use crate::engine::splat::texture::sample_tex;
    use kurbo::Point;

    /// The rows' `exp(-m)` by progression equals the direct exponential, on full bands (a
    /// narrow stroke) and interior bands (a wide one), through a tight bend.
    #[test]
    fn row_mass_progression_matches_the_direct_exponential() {
        let pts = vec![
            Point::new(10.0, 60.0),
            Point::new(30.0, 10.0),
            Point::new(40.0, 90.0),
            Point::new(70.0, 40.0),
        ];
        let mut checked = [0, 0];
        for width in [0.8, 1.1, 12.0] {
            let mut d = Drawing::new(128, 128);
            d.push(Stroke::new(0, pts.clone(), width));
            let sp = expand(&d);
            let part = &sp.parts[0];
            for smp in &part.samples {
                let se = eval_sample(&d, smp);
                if se.ext_prog.is_none() {
                    continue;
                }
                let tex = sample_tex(&d.strokes[0].texture, &part.opacity, smp.t_norm);
                for r in 0..smp.rows {
                    let e = eval_row(&se, &tex, &d.strokes[0], &part.opacity, smp, d.density, r);
                    let direct = (-e.m1 * e.h).exp();
                    assert!(
                        (e.ext - direct).abs() <= 1e-12 * direct,
                        "{} vs {direct}",
                        e.ext
                    );
                    checked[usize::from(smp.band == Band::Interior)] += 1;
                }
            }
        }
        assert!(
            checked[0] > 500 && checked[1] > 500,
            "{checked:?} full and interior rows checked"
        );
    }
}
