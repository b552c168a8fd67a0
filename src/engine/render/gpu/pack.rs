//! Packing one drawing for the device ([`JobPack`]), on the caller's thread.
//!
//! Owns: [`JobPack::new`] / [`JobPack::refill`] (each centerline sample in f32, [`GpuSample`],
//! and where it sits on its stroke, [`GpuFrame`], from [`Splats::for_each_sample`]; the
//! strokes, their control points and tables: `k`, `d`, width coefficients, texture cells, from
//! which the device evaluates each sample's extent, mass and texture), and [`unpack_grad`],
//! which reads the strokes' gradients the device returns.
//!
//! Behaviour: no extent is evaluated on the CPU; the pack's tile entries are bounded from the
//! largest scale of each sample's band ([`super::bound::entry_bound`],
//! [`crate::engine::splat::profile::sigma_bound`]). The pack holds the caller's
//! [`SharedTarget`], not a copy: the target goes up only where the device does not hold it
//! already ([`super::targets`]). The scheduler lays the packs of a batch out as one set of
//! arrays and writes them into staging memory ([`super::batch`]). Packs are refilled, not made
//! anew, so their vectors keep their memory between iterations.
//!
//! Limits: indices are u32 (a batch over 2³² entries or pixels is refused by the size check
//! before any allocation).

use super::bound::entry_bound;
use super::layout::{
    grad_len, GpuFrame, GpuSample, GpuStroke, BAND_EDGE, BAND_FULL, BAND_INTERIOR, FRAME_AT_END,
    FRAME_CAP, SAMPLE_SLOTTED, TILE,
};
use super::targets::SharedTarget;
use crate::engine::splat::device::{SampleShape, SampleView};
use crate::engine::splat::profile::{sigma_bound, Band};
use crate::engine::splat::{DrawingGrad, Splats};
use crate::engine::stroke::Drawing;
use std::mem::size_of;

/// One drawing, ready to be added to a batch.
#[derive(Debug, Default, PartialEq)]
pub struct JobPack {
    pub width: u32,
    pub height: u32,
    pub ink: f32,
    pub span: f32,
    /// The drawing's Gaussian density ρ.
    pub rho: f32,
    /// Gaussians the device makes from the samples (`shaders/rows.wgsl`).
    pub n_gauss: usize,
    /// An upper bound of the (Gaussian, tile) overlaps those Gaussians make (from each
    /// sample's rows and Gaussian scale, [`entry_bound`]): the batch's entry buffers are sized
    /// by it, and the device counts the real number (`shaders/bin.wgsl`).
    pub n_entries: usize,
    /// The target (`None` for a forward-only render), shared with the caller and the other
    /// packs of its fit, with the hash by which the scheduler finds it on the device; it is
    /// uploaded only where the device does not hold it already ([`super::targets`]).
    pub target: Option<SharedTarget>,
    /// Centerline samples, Gaussian and texture indices relative to this job: the rows
    /// kernel makes their Gaussians, the row adjoint pulls their gradients back.
    pub samples: Vec<GpuSample>,
    /// Where each sample sits on its stroke (the per-sample half of the adjoint,
    /// `shaders/adjoint.wgsl`), in the order of `samples`.
    pub frames: Vec<GpuFrame>,
    /// Every stroke's control points in f32, strokes in order.
    pub points: Vec<[f32; 2]>,
    /// The strokes: their sample ranges, texture tables and gradient ranges
    /// (`shaders/stroke_grad.wgsl`).
    pub strokes: Vec<GpuStroke>,
    /// Floats of the drawing's gradient as the device returns it ([`unpack_grad`]).
    pub n_grad: usize,
    /// Every stroke's texture table, concatenated: rows, cols, then each cell's opacity as
    /// f32 bits.
    pub tex: Vec<u32>,
    /// The most rows any one sample has (a batch with more than
    /// [`SAMPLE_ROWS`](super::layout::SAMPLE_ROWS) is refused: [`Footprint::max_rows`]).
    pub max_rows: usize,
}

impl JobPack {
    /// Packs the drawing's samples (`splats`, from [`crate::engine::splat::expand_samples_into`]
    /// or a full expansion).
    pub fn new(drawing: &Drawing, splats: &Splats, target: Option<SharedTarget>) -> Self {
        let mut p = JobPack::default();
        p.refill(drawing, splats, target);
        p
    }

    /// [`Self::new`] for a chain of iterations on the device ([`Self::refill_chain`]).
    pub fn new_chain(drawing: &Drawing, splats: &Splats, target: Option<SharedTarget>) -> Self {
        let mut p = JobPack::default();
        p.refill_chain(drawing, splats, target);
        p
    }

    /// [`Self::new`] into this pack's vectors, reusing their memory: fresh vectors of this
    /// size come from the kernel page by page, and those page faults cost more than the
    /// packing itself.
    pub fn refill(&mut self, drawing: &Drawing, splats: &Splats, target: Option<SharedTarget>) {
        self.refill_as(drawing, splats, target, false);
    }

    /// [`Self::refill`] for a chain of iterations on the device
    /// ([`super::context::GpuContext::chain`]): each sample gets its Gaussian slots
    /// ([`SampleView::slots`]) and [`SAMPLE_SLOTTED`], so `shaders/rows.wgsl` makes its
    /// rows follow the stroke's width within them as the CPU's kept layout does; the slots
    /// its rows leave empty hold Gaussians of no pixel.
    pub fn refill_chain(
        &mut self,
        drawing: &Drawing,
        splats: &Splats,
        target: Option<SharedTarget>,
    ) {
        self.refill_as(drawing, splats, target, true);
    }

    fn refill_as(
        &mut self,
        drawing: &Drawing,
        splats: &Splats,
        target: Option<SharedTarget>,
        slotted: bool,
    ) {
        self.width = drawing.width;
        self.height = drawing.height;
        self.samples.clear();
        self.frames.clear();
        self.tex.clear();
        let grid = self.tile_grid();
        (self.n_entries, self.n_grad, self.n_gauss) =
            pack_samples(drawing, splats, grid, self, slotted);
        self.ink = drawing.ink as f32;
        self.rho = drawing.density as f32;
        self.span = (drawing.paper - drawing.ink) as f32;
        self.target = target;
    }

    /// Bytes of memory the pack's vectors hold (their capacity; not the shared target's, which
    /// a pack given back to the pool no longer holds).
    pub fn heap_bytes(&self) -> usize {
        self.samples.capacity() * size_of::<GpuSample>()
            + self.frames.capacity() * size_of::<GpuFrame>()
            + self.points.capacity() * 8
            + self.strokes.capacity() * size_of::<GpuStroke>()
            + self.tex.capacity() * 4
    }

    pub fn pixels(&self) -> u64 {
        self.width as u64 * self.height as u64
    }

    /// The job's tile grid: columns and rows of [`TILE`]-px tiles.
    pub fn tile_grid(&self) -> (u32, u32) {
        (self.width.div_ceil(TILE), self.height.div_ceil(TILE))
    }

    pub fn tiles(&self) -> usize {
        let (x, y) = self.tile_grid();
        x as usize * y as usize
    }

    /// The target, for [`super::targets::TargetCache::place`] (`None` for a forward-only
    /// render).
    pub fn target_ref(&self) -> Option<&SharedTarget> {
        self.target.as_ref()
    }
}

/// The samples of a drawing in f32 with their frames, the strokes, and every stroke's
/// texture table (in stroke order; the rows of a texture of several rows read it, and the
/// stroke gradient's texture adjoint). Returns the bound of the tile entries the rows make
/// ([`entry_bound`]), the floats of the drawing's gradient and the Gaussians (`slotted`:
/// each sample with its slots and [`SAMPLE_SLOTTED`], [`JobPack::refill_chain`]; else its
/// rows, [`Splats::gaussian_count`] in all).
fn pack_samples(
    drawing: &Drawing,
    splats: &Splats,
    grid: (u32, u32),
    p: &mut JobPack,
    slotted: bool,
) -> (usize, usize, usize) {
    p.strokes.clear();
    p.strokes.reserve(drawing.strokes.len());
    p.points.clear();
    let mut grad = 0usize;
    for (i, s) in drawing.strokes.iter().enumerate() {
        p.strokes.push(GpuStroke {
            grad: grad as u32,
            points: s.points.len() as u32,
            widths: s.width.len() as u32,
            tex: p.tex.len() as u32,
            first_point: p.points.len() as u32,
            ..GpuStroke::default()
        });
        p.points
            .extend(s.points.iter().map(|q| [q.x as f32, q.y as f32]));
        grad += grad_len(s.points.len(), s.width.len(), s.texture.logits.len());
        // The stroke's table (`GpuStroke::tex`): STROKE_TABLE_HEAD words, the widths, the cells.
        p.tex.extend([
            s.texture.rows as u32,
            s.texture.cols as u32,
            (s.texture.k as f32).to_bits(),
            (s.texture.d as f32).to_bits(),
        ]);
        p.tex.extend(s.width.iter().map(|&c| (c as f32).to_bits()));
        p.tex.extend(
            splats
                .texture_opacity(i)
                .iter()
                .map(|&o| (o as f32).to_bits()),
        );
    }
    let inv_rho = 1.0 / drawing.density;
    // The entry bound of one row of each band kind, once per drawing rather than per sample:
    // the bound depends on nothing else of a sample but its rows.
    let per_row = |band: Band| entry_bound(1, sigma_bound(band) * inv_rho, grid);
    let per_row = [
        per_row(Band::Full),
        per_row(Band::Edge),
        per_row(Band::Interior),
    ];
    let mut bound = 0usize;
    let mut n_gauss = 0usize;
    let (samples, frames, strokes) = (&mut p.samples, &mut p.frames, &mut p.strokes);
    let max_rows = &mut p.max_rows;
    *max_rows = 0;
    splats.for_each_sample(drawing, |v| {
        let k = samples.len() as u32;
        let st = &mut strokes[v.stroke];
        if st.sample_end == 0 {
            st.sample_start = k;
        }
        st.sample_end = k + 1;
        let along = v.along;
        let (band, per) = match v.band {
            Band::Full => (BAND_FULL, per_row[0]),
            Band::Edge => (BAND_EDGE, per_row[1]),
            Band::Interior => (BAND_INTERIOR, per_row[2]),
        };
        // The sample's Gaussians: its rows, or in a chain the rows it may follow to.
        let n = if slotted { v.slots } else { v.rows };
        debug_assert!(slotted || v.first == n_gauss);
        bound = bound.saturating_add(n.saturating_mul(per));
        *max_rows = (*max_rows).max(n);
        let code = GpuSample::encode(v.rows, band, along);
        samples.push(GpuSample {
            first: n_gauss as u32,
            code: if slotted { code | SAMPLE_SLOTTED } else { code },
            stroke: v.stroke as u32,
            cell: v.cell as f32,
        });
        n_gauss += n;
        frames.push(frame_of(v, drawing.strokes[v.stroke].points.len()));
    });
    (bound, grad, n_gauss)
}

/// A drawing's gradient from the floats the device's stroke kernel wrote for it
/// (`shaders/stroke_grad.wgsl`, the layout of [`GpuStroke`]): control points, widths,
/// texture logits, k and d per stroke, and the density (the strokes' shares summed in f64).
/// Ink and paper are left at zero (they come from the loss sums). A slice shorter than
/// the drawing's layout (a device that returned less) leaves the rest at zero.
pub fn unpack_grad(drawing: &Drawing, g: &[f32]) -> DrawingGrad {
    let mut out = DrawingGrad::zeros(drawing);
    let mut at = 0;
    let mut take = |n: usize| {
        let s = g.get(at..at + n).unwrap_or_default();
        at += n;
        s
    };
    for sg in &mut out.strokes {
        let pts = take(2 * sg.points.len());
        for (p, xy) in sg.points.iter_mut().zip(pts.chunks_exact(2)) {
            *p = kurbo::Vec2::new(xy[0] as f64, xy[1] as f64);
        }
        let n = sg.width.len();
        for (w, &v) in sg.width.iter_mut().zip(take(n)) {
            *w = v as f64;
        }
        let n = sg.logits.len();
        for (l, &v) in sg.logits.iter_mut().zip(take(n)) {
            *l = v as f64;
        }
        if let [k, d, density] = take(3) {
            sg.k = *k as f64;
            sg.d = *d as f64;
            out.density += *density as f64;
        }
    }
    out
}

/// A sample's [`GpuFrame`].
fn frame_of(v: &SampleView, n_points: usize) -> GpuFrame {
    let (seg, t) = match v.shape {
        SampleShape::Body { segment, t } => (segment as u32, t),
        SampleShape::Cap { at_end, u, tangent } => {
            let end = if at_end { FRAME_AT_END } else { 0 };
            // No tangent: the end point's own index (see `GpuFrame::seg`).
            let other = match tangent {
                Some(e) if at_end => e.from,
                Some(e) => e.to,
                None if at_end => n_points.saturating_sub(1),
                None => 0,
            };
            (FRAME_CAP | end | other as u32, u)
        }
    };
    GpuFrame {
        seg,
        t: t as f32,
        t_norm: v.t_norm as f32,
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::super::batch::tests::assemble;
    use super::super::batch::Batch;
    use super::*;
    use crate::engine::splat;
    use crate::engine::stroke::{Stroke, Texture};
    use kurbo::Point;

    /// A drawing of one stroke that leaves the canvas at both ends (the packing tests').
    pub(crate) fn drawing(w: u32, h: u32) -> Drawing {
        let mut d = Drawing::new(w, h);
        d.push(Stroke::new(
            0,
            vec![
                Point::new(-4.0, 5.0),
                Point::new(20.0, 40.0),
                Point::new(40.0, 0.0),
                Point::new(w as f64 + 3.0, h as f64 - 6.0),
            ],
            3.0,
        ));
        d
    }

    /// Every stroke's texture is packed; each sample of a stroke with a texture of several
    /// rows points at its stroke's table, shifted by the tables of the jobs before it.
    #[test]
    fn texture_tables_are_packed_and_shifted() {
        let mut d = Drawing::new(40, 30);
        let mut s = Stroke::new(
            0,
            vec![
                Point::new(5.0, 5.0),
                Point::new(15.0, 25.0),
                Point::new(25.0, 5.0),
                Point::new(35.0, 25.0),
            ],
            5.0,
        );
        s.texture = Texture {
            rows: 2,
            cols: 3,
            logits: vec![0.0, 1.0, 2.0, -1.0, -2.0, 0.5],
            k: 1.0,
            d: 0.0,
        };
        d.push(s);
        d.push(Stroke::new(
            0,
            vec![
                Point::new(2.0, 28.0),
                Point::new(14.0, 20.0),
                Point::new(26.0, 10.0),
                Point::new(38.0, 2.0),
            ],
            2.0,
        ));
        let mut sp = splat::Splats::default();
        splat::expand_samples_into(&d, &mut sp);
        assert!(sp.gaussians.is_empty() && sp.gaussian_count() > 0);
        let target = vec![0.5; 40 * 30];
        let p = JobPack::new(&d, &sp, Some(SharedTarget::new(&target)));
        assert_eq!(
            p,
            JobPack::new(&d, &splat::expand(&d), Some(SharedTarget::new(&target)))
        );
        // Per stroke: rows, cols, k, d, the one width coefficient, the cells.
        assert_eq!(p.tex.len(), (4 + 1 + 6) + (4 + 1 + 1));
        assert_eq!(&p.tex[..2], &[2, 3]);
        assert_eq!(&p.tex[2..4], &[1.0f32.to_bits(), 0.0f32.to_bits()]);
        assert_eq!(p.tex[4], (d.strokes[0].width[0] as f32).to_bits());
        assert_eq!(&p.tex[11..13], &[1, 1]);
        assert_eq!((p.strokes[0].tex, p.strokes[1].tex), (0, 11));
        let o1 = f32::from_bits(p.tex[6]);
        assert!((o1 - 1.0 / (1.0 + (-1.0f32).exp())).abs() < 1e-6);
        let textured: Vec<&GpuSample> = p.samples.iter().filter(|s| s.along()).collect();
        assert!(!textured.is_empty() && textured.len() < p.samples.len());
        assert!(textured.iter().all(|s| s.stroke == 0 && s.cell > 0.0));
        let mut b = Batch::default();
        b.plan(&[&p, &p]);
        let x = assemble(&b, &[&p, &p]);
        assert_eq!(x.tex.len(), 34);
        assert_eq!(&x.tex[17..], &p.tex[..]);
        let second = &x.samples[p.samples.len()..];
        assert!(second.iter().all(|s| !s.along() || s.stroke == 2));
        assert_eq!((x.strokes[2].tex, x.strokes[3].tex), (17, 28));
    }

    /// The strokes' gradient ranges tile the job's gradient, and [`unpack_grad`] reads each
    /// stroke's points, widths, cells, k, d from its own range; the density is the sum of
    /// the strokes' shares.
    #[test]
    fn stroke_gradients_unpack_from_their_ranges() {
        let mut d = drawing(60, 40);
        let mut s = d.strokes[0].clone();
        s.points.extend([
            Point::new(50.0, 30.0),
            Point::new(55.0, 5.0),
            Point::new(20.0, 20.0),
        ]);
        s.width = vec![2.0, 0.5];
        s.texture = Texture {
            rows: 2,
            cols: 2,
            logits: vec![0.0; 4],
            k: 1.0,
            d: 0.0,
        };
        d.push(s);
        let p = JobPack::new(&d, &splat::expand(&d), None);
        assert_eq!(p.strokes.len(), 2);
        let len1 = grad_len(4, 1, 1);
        assert_eq!((p.strokes[0].grad, p.strokes[1].grad), (0, len1 as u32));
        assert_eq!(p.n_grad, len1 + grad_len(7, 2, 4));
        // Each stroke's samples are its own, in order, and cover the job's.
        assert_eq!(p.strokes[0].sample_start, 0);
        assert_eq!(p.strokes[0].sample_end, p.strokes[1].sample_start);
        assert_eq!(p.strokes[1].sample_end as usize, p.samples.len());
        let floats: Vec<f32> = (0..p.n_grad).map(|i| i as f32).collect();
        let g = unpack_grad(&d, &floats);
        let o = len1 as f64;
        assert_eq!(g.strokes[0].points[3], kurbo::Vec2::new(6.0, 7.0));
        assert_eq!(g.strokes[1].points[0], kurbo::Vec2::new(o, o + 1.0));
        assert_eq!(g.strokes[1].width, vec![o + 14.0, o + 15.0]);
        assert_eq!(
            g.strokes[1].logits,
            vec![o + 16.0, o + 17.0, o + 18.0, o + 19.0]
        );
        assert_eq!((g.strokes[1].k, g.strokes[1].d), (o + 20.0, o + 21.0));
        assert_eq!(g.density, (len1 - 1) as f64 + o + 22.0);
        assert_eq!((g.ink, g.paper), (0.0, 0.0));
        // Short read-backs leave zeros, never panic.
        let short = unpack_grad(&d, &floats[..5]);
        assert_eq!(short.strokes[1], DrawingGrad::zeros(&d).strokes[1]);
    }

    /// A pack refilled with another drawing equals a new pack of it: nothing of the last
    /// drawing (its target, samples, textures, entries) is left over.
    #[test]
    fn a_refilled_pack_equals_a_new_one() {
        let (big, small) = (drawing(90, 70), drawing(33, 20));
        let (sb, ss) = (splat::expand(&big), splat::expand(&small));
        let target = SharedTarget::new(&[0.25; 90 * 70]);
        let mut p = JobPack::new(&big, &sb, Some(target.clone()));
        assert!(!p.samples.is_empty() && p.target_ref().is_some());
        p.refill(&small, &ss, None);
        assert_eq!(p, JobPack::new(&small, &ss, None));
        let small_target = SharedTarget::new(&[0.75; 33 * 20]);
        p.refill(&small, &ss, Some(small_target.clone()));
        assert_eq!(p, JobPack::new(&small, &ss, Some(small_target)));
        p.refill(&big, &sb, Some(target.clone()));
        assert_eq!(p, JobPack::new(&big, &sb, Some(target)));
    }
}
