//! Removing the low-SNR bias of code-domain response recovery by regressing
//! codes on exposures (the forward direction).
//!
//! Debevec–Malik estimate g(z) as the mean of ln E_i Δt_j over the (i, j)
//! that produced code z: a conditional mean E[ln X | z]. With sensor noise of
//! variance σ² that is biased towards the bulk of the scene's exposure
//! distribution p (Tweedie: E[X | z] ≈ X_z + σ²·d ln p/dX), which near black
//! — a few tens of electrons — reaches several percent. Regressing the other
//! way is not biased by noise in z: E[z | X] is the noise-free curve f(X) up
//! to ½ f''σ², negligible on a camera curve. So, from the first solve:
//! 1. for each sample i and frame j, ln X_ij = ln E_i^(−j) + ln Δt_j, with
//!    ln E_i^(−j) the weighted mean over the sample's *other* frames, so that
//!    its error is independent of the noise in z_ij;
//! 2. average z over 1%-wide bins of ln X (every code, clipped and black
//!    ones included — they are part of E[z | X]) and make it monotone;
//! 3. invert: g(z) is the ln X where that curve crosses z (linear
//!    interpolation); codes it never crosses keep the first solve's value.

use super::response::make_monotone;
use super::samples::Samples;

/// Width of the ln X bins.
const BIN_WIDTH: f64 = 0.01;
/// Whittaker smoothing weight on second differences (bins of 1%): the
/// forward curve is smoothed over about ten percent of exposure.
const SMOOTHING: f64 = 10_000.0;

/// Whittaker–Eilers smoother (Eilers 2003, "A perfect smoother"): minimises
/// Σ w_k (y_k − s_k)² + μ Σ (Δ² s)_k², a pentadiagonal SPD system solved by
/// banded LDLᵀ in O(m).
pub fn whittaker(y: &[f64], w: &[f64], mu: f64) -> Vec<f64> {
    let m = y.len();
    if m < 3 {
        return y.to_vec();
    }
    // Bands of A = W + μ DᵀD: a0 (diagonal), a1, a2 (super-diagonals).
    let mut a0: Vec<f64> = w.iter().map(|v| v + 1e-9).collect();
    let mut a1 = vec![0.0; m];
    let mut a2 = vec![0.0; m];
    for k in 0..m - 2 {
        let idx = [k, k + 1, k + 2];
        let d = [1.0, -2.0, 1.0];
        for p in 0..3 {
            a0[idx[p]] += mu * d[p] * d[p];
            if p + 1 < 3 {
                a1[idx[p]] += mu * d[p] * d[p + 1];
            }
            if p + 2 < 3 {
                a2[idx[p]] += mu * d[p] * d[p + 2];
            }
        }
    }
    // LDLᵀ with unit-lower L of bandwidth 2.
    let (mut dd, mut l1, mut l2) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
    for i in 0..m {
        let mut di = a0[i];
        if i >= 1 {
            di -= l1[i - 1] * l1[i - 1] * dd[i - 1];
        }
        if i >= 2 {
            di -= l2[i - 2] * l2[i - 2] * dd[i - 2];
        }
        dd[i] = di;
        if i + 1 < m {
            let mut v = a1[i];
            if i >= 1 {
                v -= l1[i - 1] * l2[i - 1] * dd[i - 1];
            }
            l1[i] = v / di;
        }
        if i + 2 < m {
            l2[i] = a2[i] / di;
        }
    }
    let mut z: Vec<f64> = y.iter().zip(w).map(|(a, b)| a * b).collect();
    for i in 0..m {
        if i >= 1 {
            z[i] -= l1[i - 1] * z[i - 1];
        }
        if i >= 2 {
            z[i] -= l2[i - 2] * z[i - 2];
        }
    }
    for i in 0..m {
        z[i] /= dd[i];
    }
    for i in (0..m).rev() {
        if i + 1 < m {
            z[i] -= l1[i] * z[i + 1];
        }
        if i + 2 < m {
            z[i] -= l2[i] * z[i + 2];
        }
    }
    z
}

/// Refines channel `c` of a first-solve curve `g` (per bin) with weights `w`.
pub fn forward_refine(s: &Samples, c: usize, g: &[f64], w: &[f64]) -> Vec<f64> {
    let n = g.len();
    let mut pairs: Vec<(f64, f64)> = Vec::with_capacity(s.len() * s.frames());
    for i in 0..s.len() {
        let terms: Vec<(f64, f64)> = (0..s.frames())
            .map(|j| {
                let z = s.bin(i, j, c);
                (w[z], g[z] - s.log_t[j])
            })
            .collect();
        let (tw, twv) = terms.iter().fold((0.0, 0.0), |a, t| (a.0 + t.0, a.1 + t.0 * t.1));
        for j in 0..s.frames() {
            let (wj, vj) = terms[j];
            let rest = tw - wj;
            // Need a well-measured estimate from the other frames.
            if rest <= 0.05 * tw.max(1e-300) || rest <= 0.0 {
                continue;
            }
            let ln_e = (twv - wj * vj) / rest;
            pairs.push((ln_e + s.log_t[j], s.bin(i, j, c) as f64));
        }
    }
    if pairs.len() < 4 * n {
        return g.to_vec();
    }
    // Fixed-width bins of ln X (1%): a region of constant radiance (a flat
    // patch seen in one frame) falls into one or two bins and contributes one
    // point (X_c, E[z | X_c]) — equal-count bins would split it into many
    // points at the same X with different mean codes.
    let mut bins: std::collections::BTreeMap<i64, (f64, f64, f64)> = std::collections::BTreeMap::new();
    for (lx, z) in &pairs {
        let e = bins.entry((lx / BIN_WIDTH).floor() as i64).or_insert((0.0, 0.0, 0.0));
        e.0 += lx;
        e.1 += z;
        e.2 += 1.0;
    }
    // A regular grid from the first to the last bin; empty bins get weight 0.
    let (lo, hi) = match (bins.keys().next(), bins.keys().next_back()) {
        (Some(&a), Some(&b)) => (a, b),
        _ => return g.to_vec(),
    };
    let m = (hi - lo + 1) as usize;
    let xs: Vec<f64> = (0..m)
        .map(|k| (lo + k as i64) as f64 * BIN_WIDTH + 0.5 * BIN_WIDTH)
        .collect();
    let mut y = vec![0.0; m];
    let mut ws = vec![0.0; m];
    for (&k, &(_, sz, cnt)) in &bins {
        let i = (k - lo) as usize;
        y[i] = sz / cnt;
        ws[i] = cnt;
    }
    let mut zs = whittaker(&y, &ws, SMOOTHING);
    make_monotone(&mut zs, &ws.iter().map(|v| v + 1e-6).collect::<Vec<_>>());
    // Crossing points; codes between crossings are interpolated (in g),
    // codes beyond them keep the first solve's shape.
    let mut crossed: Vec<Option<f64>> = vec![None; n];
    for (z, slot) in crossed.iter_mut().enumerate().take(n - 1).skip(1) {
        let target = z as f64;
        if let Some(k) = (1..zs.len()).find(|&k| zs[k - 1] <= target && zs[k] >= target && zs[k] > zs[k - 1]) {
            let t = (target - zs[k - 1]) / (zs[k] - zs[k - 1]);
            *slot = Some(xs[k - 1] + t * (xs[k] - xs[k - 1]));
        }
    }
    let known: Vec<usize> = (0..n).filter(|&z| crossed[z].is_some()).collect();
    if known.len() < 2 {
        return g.to_vec();
    }
    let mut out = g.to_vec();
    for w2 in known.windows(2) {
        let (a, b) = (w2[0], w2[1]);
        let (ga, gb) = (crossed[a].unwrap_or(g[a]), crossed[b].unwrap_or(g[b]));
        for (z, o) in out.iter_mut().enumerate().take(b + 1).skip(a) {
            let t = (z - a) as f64 / (b - a) as f64;
            *o = ga * (1.0 - t) + gb * t;
        }
    }
    let (first, last) = (known[0], known[known.len() - 1]);
    let (d0, d1) = (out[first] - g[first], out[last] - g[last]);
    for z in 0..first {
        out[z] = g[z] + d0;
    }
    for z in last + 1..n {
        out[z] = g[z] + d1;
    }
    // Keep the gauge of the first solve: g(z_mid) unchanged.
    let shift = g[n / 2] - out[n / 2];
    out.iter_mut().for_each(|v| *v += shift);
    out
}
