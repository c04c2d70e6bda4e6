//! Response recovery after Robertson, Borman & Stevenson (JEI 2003): an
//! iterative maximum-likelihood estimate alternating between irradiances and
//! the inverse response.
//!
//! With x(z) the relative exposure of code z, t_j the effective exposures and
//! w(z) a Gaussian-like certainty weight (here the hat, which is zero at both
//! ends):
//!   E_i  = Σ_j w(z_ij) t_j x(z_ij) / Σ_j w(z_ij) t_j²
//!   x(m) = mean over {(i, j) : z_ij = m} of E_i t_j
//! then x is normalised so that x(z_mid) = 1, until no observed code's ln x
//! moves by more than [`TOLERANCE`] in a round. Codes never observed are
//! filled by log-linear interpolation, and the curve is made monotone.
//!
//! Convergence is slow — there is no smoothness prior to damp the periodic
//! component that exposure ratios leave weakly determined — so the stopping
//! rule matters: on a noise-free gamma-2.2 stack at the paper's six stops the
//! worst code over 10–245 is 6.1% after 10 rounds, 3.7% after 30, 2.1% after
//! 100 and 1.8% after 300 (Debevec–Malik: 0.3%).

use rayon::prelude::*;

use super::debevec::{data_residual, hat, RecoveryReport};
use super::response::{make_monotone_by_counts, Response};
use super::samples::Samples;

/// Largest change of ln x at an observed code that still counts as progress.
pub const TOLERANCE: f64 = 1e-4;

/// Rounds [`recover`] stops at if it has not converged ([`TOLERANCE`]).
pub const MAX_ROUNDS: usize = 1000;

/// Recovers a response by rounds of Robertson's method until it converges
/// or `iterations` rounds have run. The
/// report has the data residual (hat-weighted, as Debevec's) but no
/// condition number or λ: the method is an iteration, not one linear solve.
pub fn recover(s: &Samples, iterations: usize) -> Option<(Response, RecoveryReport)> {
    let started = std::time::Instant::now();
    let mut report = RecoveryReport::new(s.len());
    report.model = "robertson".into();
    let n = s.bins;
    let t: Vec<f64> = s.log_t.iter().map(|l| l.exp()).collect();
    let w: Vec<f64> = (0..n).map(|z| hat(z, n)).collect();
    // Channels are independent: iterate them in parallel.
    let fits: Vec<Option<(Vec<f64>, usize, f64)>> = (0..3usize)
        .into_par_iter()
        .map(|c| channel(s, c, &t, &w, iterations))
        .collect();
    let mut curves: [Vec<f64>; 3] = Default::default();
    for (c, fit) in fits.into_iter().enumerate() {
        let (g, fixes, residual) = fit?;
        report.monotone_fixes[c] = fixes;
        report.residual_rms[c] = residual;
        curves[c] = g;
    }
    let mut r = Response {
        bits: s.bits,
        log_exposure: s.expand(curves),
    };
    report.scale_ln = r.normalise();
    report.span_stops = r.span_stops();
    report.elapsed = started.elapsed();
    Some((r, report))
}

/// One channel's rounds: the per-bin curve g = ln x, the codes the monotone
/// projection moved, and the data residual; `None` if the middle code's
/// exposure collapses (no usable pair).
fn channel(s: &Samples, c: usize, t: &[f64], w: &[f64], iterations: usize) -> Option<(Vec<f64>, usize, f64)> {
    let n = s.bins;
    let mid = n / 2;
    // Start linear: x(z) = z / z_mid.
    let mut x: Vec<f64> = (0..n).map(|z| (z as f64).max(0.5) / mid as f64).collect();
    let mut e = vec![0.0; s.len()];
    let mut rounds = 0;
    for _ in 0..iterations.max(1) {
        rounds += 1;
        let before: Vec<f64> = x.iter().map(|v| v.max(1e-300).ln()).collect();
        for (i, ei) in e.iter_mut().enumerate() {
            let (mut num, mut den) = (0.0, 0.0);
            for (j, tj) in t.iter().enumerate() {
                let z = s.bin(i, j, c);
                num += w[z] * tj * x[z];
                den += w[z] * tj * tj;
            }
            *ei = if den > 0.0 { num / den } else { 0.0 };
        }
        let mut sum = vec![0.0; n];
        let mut cnt = vec![0u32; n];
        for (i, ei) in e.iter().enumerate() {
            if *ei <= 0.0 {
                continue;
            }
            for (j, tj) in t.iter().enumerate() {
                let z = s.bin(i, j, c);
                sum[z] += ei * tj;
                cnt[z] += 1;
            }
        }
        for z in 0..n {
            if cnt[z] > 0 {
                x[z] = sum[z] / cnt[z] as f64;
            }
        }
        if x[mid] <= 0.0 || !x[mid].is_finite() {
            return None;
        }
        let norm = x[mid];
        x.iter_mut().for_each(|v| *v /= norm);
        let moved = (0..n)
            .filter(|&z| cnt[z] > 0)
            .map(|z| (x[z].max(1e-300).ln() - before[z]).abs())
            .fold(0.0, f64::max);
        if moved < TOLERANCE {
            break;
        }
    }
    tracing::debug!(channel = c, rounds, "Robertson recovery");
    let counts = s.code_counts(c);
    let mut g: Vec<f64> = x.iter().map(|v| v.max(1e-12).ln()).collect();
    fill_unobserved(&mut g, &counts);
    let fixes = make_monotone_by_counts(&mut g, &counts);
    let residual = data_residual(s, c, &g, w);
    Some((g, fixes, residual))
}

/// Interpolates g over codes with no observation (linearly in ln x between
/// observed neighbours; constant-slope extrapolation at the ends).
fn fill_unobserved(g: &mut [f64], counts: &[u32]) {
    let seen: Vec<usize> = (0..g.len()).filter(|&z| counts[z] > 0).collect();
    if seen.len() < 2 {
        return;
    }
    for pair in seen.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        for z in a + 1..b {
            let t = (z - a) as f64 / (b - a) as f64;
            g[z] = g[a] * (1.0 - t) + g[b] * t;
        }
    }
    let (first, second) = (seen[0], seen[1]);
    let slope = (g[second] - g[first]) / (second - first) as f64;
    for z in 0..first {
        g[z] = g[first] - slope * (first - z) as f64;
    }
    let (last, prev) = (seen[seen.len() - 1], seen[seen.len() - 2]);
    let slope = (g[last] - g[prev]) / (last - prev) as f64;
    for z in last + 1..g.len() {
        g[z] = g[last] + slope * (z - last) as f64;
    }
}
