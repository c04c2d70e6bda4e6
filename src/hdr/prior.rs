//! The smoothness prior with a free polynomial: polynomials of low degree in
//! u = ln(z + ½), over the codes the data cover, cost the prior nothing.
//!
//! Debevec–Malik penalise g''(z)². [`super::debevec`] takes the second
//! difference against u = ln(z + ½), whose null space {a + b·u} holds every
//! pure gamma curve. Real curves are not pure gammas: sRGB's
//! g = 2.4 ln(z/255 + 0.055) + c bends in u where z/255 is near 0.055 (codes
//! 5–40), and the prior pulls that bend straight: measured on the simulator
//! (sRGB), +2.4% at codes 15–20 with λ = 16, growing with λ.
//!
//! Here the polynomials u², …, u^DEGREE over the covered codes join the
//! prior's null space: the prior becomes λ' w̄ ‖(I − Π) D g‖², with
//! Π = DB (BᵀDᵀDB)⁻¹ BᵀDᵀ the projector onto the stencil D applied to the
//! basis B — that is, min over c of ‖D(g − Bc)‖², the polynomial fitted
//! jointly with the data — which adds the rank-(DEGREE − 1) correction
//! −λ' w̄ (DᵀDB) M⁻¹ (DᵀDB)ᵀ, M = BᵀDᵀDB, to the normal matrix. Beyond the
//! covered codes each column continues linearly in u (the stencil's null
//! space), so there the prior is the plain one. The polynomial form after
//! Mitsunaga & Nayar (CVPR 1999).

use crate::linalg::{cholesky, cholesky_solve};

/// The second difference at bin `z` taken against u = ln(z + ½) instead of
/// z, scaled to the uniform stencil's size: [h̄/h₁, −(h̄/h₁ + h̄/h₂), h̄/h₂]
/// with h₁ = u_z − u_{z−1}, h₂ = u_{z+1} − u_z, h̄ = (h₁ + h₂)/2 (a divided
/// difference on the u grid). Its null space is {a + b·ln z}, so a gamma
/// curve — ln X = γ ln z + c — costs nothing, where the plain [1, −2, 1]
/// charges it γ/z² and flattens the curve near black, where g = ln X turns
/// fastest. Far from black it tends to [1, −2, 1].
pub fn curvature_stencil(z: usize) -> [f64; 3] {
    let u = |k: usize| (k as f64 + 0.5).ln();
    let (h1, h2) = (u(z) - u(z - 1), u(z + 1) - u(z));
    let hbar = 0.5 * (h1 + h2);
    [hbar / h1, -(hbar / h1 + hbar / h2), hbar / h2]
}

/// Degree of the free polynomial in u.
pub const DEGREE: usize = 6;
/// Samples a code needs to count as covered.
pub const MIN_SUPPORT: f64 = 20.0;

/// The basis columns u², …, u^DEGREE (u scaled to [−1, 1] over the bins
/// `covered` says are covered), continued linearly in u beyond them. Empty
/// if too few bins are covered.
pub fn free_basis(n: usize, covered: &dyn Fn(usize) -> bool) -> Vec<Vec<f64>> {
    let cov: Vec<usize> = (1..n.saturating_sub(1)).filter(|&z| covered(z)).collect();
    let (Some(&lo), Some(&hi)) = (cov.first(), cov.last()) else {
        return Vec::new();
    };
    if cov.len() < 4 * (DEGREE + 1) || hi <= lo + 1 {
        return Vec::new();
    }
    let u = |z: usize| (z as f64 + 0.5).ln();
    let (ua, ub) = (u(lo), u(hi));
    let x = |z: usize| 2.0 * (u(z) - ua) / (ub - ua) - 1.0;
    (2..=DEGREE)
        .map(|k| {
            let k = k as i32;
            let f = |z: usize| x(z).powi(k);
            let df = |z: usize| f64::from(k) * x(z).powi(k - 1) * 2.0 / (ub - ua);
            (0..n)
                .map(|z| {
                    if z < lo {
                        f(lo) + df(lo) * (u(z) - u(lo))
                    } else if z > hi {
                        f(hi) + df(hi) * (u(z) - u(hi))
                    } else {
                        f(z)
                    }
                })
                .collect()
        })
        .collect()
}

/// Adds `ws`·(DᵀD − (DᵀDB) M⁻¹ (DᵀDB)ᵀ) to the n×n matrix `a`, with D the
/// rows [`curvature_stencil`] at z = 1..n−1 and B the columns `basis`.
/// Returns false if M is singular (then only the plain prior was added).
pub fn add_prior(a: &mut [f64], n: usize, ws: f64, basis: &[Vec<f64>]) -> bool {
    for z in 1..n - 1 {
        let v = curvature_stencil(z);
        for p in 0..3 {
            for q in 0..3 {
                a[(z - 1 + p) * n + (z - 1 + q)] += ws * v[p] * v[q];
            }
        }
    }
    let m = basis.len();
    if m == 0 {
        return true;
    }
    let mut g = vec![0.0; n * m];
    let mut mm = vec![0.0; m * m];
    for z in 1..n - 1 {
        let v = curvature_stencil(z);
        let db: Vec<f64> = basis
            .iter()
            .map(|b| (0..3).map(|p| v[p] * b[z - 1 + p]).sum())
            .collect();
        for p in 0..3 {
            for k in 0..m {
                g[(z - 1 + p) * m + k] += v[p] * db[k];
            }
        }
        for k in 0..m {
            for l in 0..m {
                mm[k * m + l] += db[k] * db[l];
            }
        }
    }
    let Some(lm) = cholesky(&mm, m) else { return false };
    for i in 0..n {
        let gi: Vec<f64> = (0..m).map(|k| g[i * m + k]).collect();
        let y = cholesky_solve(&lm, m, &gi);
        for j in 0..n {
            let d: f64 = (0..m).map(|k| g[j * m + k] * y[k]).sum();
            a[j * n + i] -= ws * d;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cost(a: &[f64], n: usize, g: &[f64]) -> f64 {
        (0..n)
            .map(|i| (0..n).map(|j| g[i] * a[i * n + j] * g[j]).sum::<f64>())
            .sum()
    }

    /// Over the covered codes a polynomial of degree ≤ 6 in u costs nothing,
    /// nor does a + b·u anywhere; a kink still costs, and the plain prior
    /// charges the polynomial.
    #[test]
    fn polynomials_in_ln_z_are_free_and_other_curvature_is_not() {
        let n = 64;
        let basis = free_basis(n, &|_| true);
        assert_eq!(basis.len(), DEGREE - 1);
        let mut a = vec![0.0; n * n];
        assert!(add_prior(&mut a, n, 1.0, &basis));
        let u = |z: usize| (z as f64 + 0.5).ln();
        // 0.3 + 1.7u + 0.4x³ − 0.2x⁶ (x = u scaled), through the basis.
        let poly: Vec<f64> = (0..n)
            .map(|z| 0.3 + 1.7 * u(z) + 0.4 * basis[1][z] - 0.2 * basis[4][z])
            .collect();
        let x = |z: usize| 2.0 * (u(z) - u(1)) / (u(n - 2) - u(1)) - 1.0;
        assert!((basis[4][20] - x(20).powi(6)).abs() < 1e-12);
        let on_poly = cost(&a, n, &poly);
        assert!(on_poly.abs() < 1e-9, "{on_poly}");
        let kink: Vec<f64> = (0..n)
            .map(|z| if z > 30 { (z - 30) as f64 * 0.05 } else { 0.0 })
            .collect();
        assert!(cost(&a, n, &kink) > 1e-3, "{}", cost(&a, n, &kink));
        let mut plain = vec![0.0; n * n];
        assert!(add_prior(&mut plain, n, 1.0, &[]));
        assert!(cost(&plain, n, &poly) > 1e-3, "{}", cost(&plain, n, &poly));
        // Few covered codes: no basis (the plain prior).
        assert!(free_basis(n, &|z| z % 20 == 0).is_empty());
    }

    /// Beyond the covered codes each column is linear in u, so the plain
    /// prior's null space.
    #[test]
    fn columns_continue_linearly_in_ln_z_beyond_the_covered_codes() {
        let n = 256;
        let basis = free_basis(n, &|z| (40..=200).contains(&z));
        let u = |z: usize| (z as f64 + 0.5).ln();
        for b in &basis {
            for z in [2, 10, 20, 30] {
                assert!(
                    (curvature_stencil(z)
                        .iter()
                        .zip(&b[z - 1..=z + 1])
                        .map(|(v, x)| v * x)
                        .sum::<f64>())
                    .abs()
                        < 1e-9
                );
            }
            let s1 = (b[30] - b[10]) / (u(30) - u(10));
            let s2 = (b[39] - b[30]) / (u(39) - u(30));
            assert!((s1 - s2).abs() < 1e-9, "{s1} {s2}");
        }
    }
}
