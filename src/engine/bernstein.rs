//! The Bernstein basis of a width polynomial, for the optimiser.
//!
//! A stroke stores its half-width as monomial coefficients, `w(T) = Σ a_k T^k` (the JSON
//! format). Adam steps them in the Bernstein basis of the same degree m instead,
//! `w(T) = Σ b_i C(m,i) T^i (1-T)^(m-i)`: each `b_i` acts mostly near `T = i/m`, the basis
//! functions are non-negative and sum to one, so `min b_i` bounds the width from below and a
//! step of δ on every coefficient moves the width by at most δ. In the monomial basis the
//! same step moved `w(1)` by (m+1)·δ, and the high coefficients, which cancel one another,
//! let a long stroke's width swing through zero (blobs along textured strokes).
//!
//! The maps are exact (a change of basis of the same space); written here because no crate
//! we use converts polynomial bases, and they are a few lines. Limits: coefficients grow like
//! `C(m, m/2)`, so a round trip moves the width by about 1e-13 px at degree 8 (what we fit),
//! 2e-8 px at 20 and 3e-3 px at 30; above [`MAX_DEGREE`] the optimiser steps the monomials
//! as they are (an imported polynomial of such a degree is that ill-conditioned anyway).

/// Highest degree stepped in the Bernstein basis.
pub const MAX_DEGREE: usize = 20;

/// Binomial coefficient `C(n, k)` as f64 (exact for the degrees used here).
fn binom(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |c, j| c * (n - j) as f64 / (j + 1) as f64)
}

/// Bernstein coefficients of the polynomial with monomial coefficients `a` (degree
/// `a.len() - 1`): `b_i = Σ_{k≤i} C(i,k) / C(m,k) · a_k`.
pub fn from_monomial(a: &[f64]) -> Vec<f64> {
    let m = a.len().saturating_sub(1);
    (0..a.len())
        .map(|i| (0..=i).map(|k| binom(i, k) / binom(m, k) * a[k]).sum())
        .collect()
}

/// Monomial coefficients of the polynomial with Bernstein coefficients `b`:
/// `a_k = C(m,k) Σ_{i≤k} (-1)^(k-i) C(k,i) b_i`.
pub fn to_monomial(b: &[f64]) -> Vec<f64> {
    let m = b.len().saturating_sub(1);
    (0..b.len())
        .map(|k| {
            let s: f64 = (0..=k)
                .map(|i| {
                    let sign = if (k - i) % 2 == 0 { 1.0 } else { -1.0 };
                    sign * binom(k, i) * b[i]
                })
                .sum();
            binom(m, k) * s
        })
        .collect()
}

/// Gradient with respect to the Bernstein coefficients, from the gradient `ga` with respect
/// to the monomial ones (the transpose of [`to_monomial`]'s matrix applied to `ga`).
pub fn pull_gradient(ga: &[f64]) -> Vec<f64> {
    let m = ga.len().saturating_sub(1);
    (0..ga.len())
        .map(|i| {
            (i..ga.len())
                .map(|k| {
                    let sign = if (k - i) % 2 == 0 { 1.0 } else { -1.0 };
                    binom(m, k) * sign * binom(k, i) * ga[k]
                })
                .sum()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval_monomial(a: &[f64], t: f64) -> f64 {
        a.iter().rev().fold(0.0, |acc, &c| acc * t + c)
    }

    fn eval_bernstein(b: &[f64], t: f64) -> f64 {
        let m = b.len() - 1;
        b.iter()
            .enumerate()
            .map(|(i, &c)| c * binom(m, i) * t.powi(i as i32) * (1.0 - t).powi((m - i) as i32))
            .sum()
    }

    const A: [f64; 9] = [2.0, -1.5, 3.0, 0.25, -4.0, 1.0, 0.5, -0.75, 2.5];

    #[test]
    fn both_bases_describe_the_same_polynomial() {
        for deg in [0usize, 1, 3, 8] {
            let a = &A[..=deg];
            let b = from_monomial(a);
            for j in 0..=20 {
                let t = j as f64 / 20.0;
                let (wa, wb) = (eval_monomial(a, t), eval_bernstein(&b, t));
                assert!((wa - wb).abs() < 1e-12, "degree {deg}, T {t}: {wa} vs {wb}");
            }
            let back = to_monomial(&b);
            for (x, y) in a.iter().zip(&back) {
                assert!((x - y).abs() < 1e-12, "degree {deg}: {a:?} -> {back:?}");
            }
        }
        // A constant is all its Bernstein coefficients; the ends are b_0 and b_m.
        assert_eq!(from_monomial(&[1.5, 0.0, 0.0]), vec![1.5, 1.5, 1.5]);
        let b = from_monomial(&A);
        assert!((b[0] - eval_monomial(&A, 0.0)).abs() < 1e-12);
        assert!((b[8] - eval_monomial(&A, 1.0)).abs() < 1e-12);
    }

    /// ⟨g_a, a(b + δ)⟩ - ⟨g_a, a(b)⟩ = ⟨pull_gradient(g_a), δ⟩ for a linear loss.
    #[test]
    fn the_pulled_gradient_is_the_chain_rule() {
        let ga = [0.3, -1.0, 2.0, 0.7, -0.2, 1.1, -0.9, 0.4, 0.05];
        let b = from_monomial(&A);
        let gb = pull_gradient(&ga);
        for i in 0..b.len() {
            let mut bp = b.clone();
            bp[i] += 1.0;
            let (a0, a1) = (to_monomial(&b), to_monomial(&bp));
            let dl: f64 = ga
                .iter()
                .zip(a1.iter().zip(&a0))
                .map(|(g, (x, y))| g * (x - y))
                .sum();
            assert!(
                (dl - gb[i]).abs() < 1e-9,
                "coefficient {i}: {dl} vs {}",
                gb[i]
            );
        }
    }
}
