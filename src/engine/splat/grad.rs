//! The gradient of a drawing's parameters: what the adjoint, the texture's adjoint and the GPU
//! backend's read-back add into, and what the optimiser steps with.
//!
//! Owns: [`DrawingGrad`] (per stroke a [`StrokeGrad`], plus the ink and paper levels and the
//! density) and its shaping and scaling.
//!
//! Limits: plain data shaped like its drawing ([`DrawingGrad::zeros`]); nothing here checks that
//! a gradient belongs to the drawing it is applied to.

use crate::engine::stroke::Drawing;
use kurbo::Vec2;

/// Gradients of the loss with respect to every parameter of a drawing.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DrawingGrad {
    pub strokes: Vec<StrokeGrad>,
    pub ink: f64,
    pub paper: f64,
    pub density: f64,
}

/// Gradients for one stroke, laid out like the stroke's parameters.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StrokeGrad {
    pub points: Vec<Vec2>,
    pub width: Vec<f64>,
    pub logits: Vec<f64>,
    pub k: f64,
    pub d: f64,
}

impl DrawingGrad {
    /// Every component times `k` (the fit scales the gradient of the mean over pixels to
    /// that of their sum, so Adam's ε is negligible).
    pub fn scale(&mut self, k: f64) {
        for s in &mut self.strokes {
            s.points.iter_mut().for_each(|p| *p *= k);
            s.width.iter_mut().for_each(|w| *w *= k);
            s.logits.iter_mut().for_each(|l| *l *= k);
            s.k *= k;
            s.d *= k;
        }
        self.ink *= k;
        self.paper *= k;
        self.density *= k;
    }

    /// Zero gradients shaped like `drawing`.
    pub fn zeros(drawing: &Drawing) -> Self {
        DrawingGrad {
            strokes: drawing
                .strokes
                .iter()
                .map(|s| StrokeGrad {
                    points: vec![Vec2::ZERO; s.points.len()],
                    width: vec![0.0; s.width.len()],
                    logits: vec![0.0; s.texture.logits.len()],
                    k: 0.0,
                    d: 0.0,
                })
                .collect(),
            ink: 0.0,
            paper: 0.0,
            density: 0.0,
        }
    }
}
