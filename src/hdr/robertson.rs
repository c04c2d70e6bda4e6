//! Response recovery after Robertson, Borman & Stevenson (JEI 2003): an
//! iterative maximum-likelihood estimate alternating between irradiances and
//! the inverse response.
//!
//! With x(z) the relative exposure of code z, t_j the effective exposures and
//! w(z) a Gaussian-like certainty weight (here the hat, which is zero at both
//! ends):
//!   E_i  = Σ_j w(z_ij) t_j x(z_ij) / Σ_j w(z_ij) t_j²
//!   x(m) = mean over {(i, j) : z_ij = m} of E_i t_j
//! then x is normalised so that x(z_mid) = 1. Codes never observed are filled
//! by log-linear interpolation, and the curve is made monotone.

use super::debevec::{data_residual, hat, RecoveryReport};
use super::response::{make_monotone, Response};
use super::samples::Samples;

/// Recovers a response by `iterations` rounds of Robertson's method. The
/// report has the data residual (hat-weighted, as Debevec's) but no
/// condition number or λ: the method is an iteration, not one linear solve.
pub fn recover(s: &Samples, iterations: usize) -> Option<(Response, RecoveryReport)> {
    let started = std::time::Instant::now();
    let mut report = RecoveryReport {
        residual_rms: [0.0; 3],
        condition: [f64::NAN; 3],
        lambda: [0.0; 3],
        monotone_fixes: [0; 3],
        scale_ln: [0.0; 3],
        span_stops: [0.0; 3],
        samples: s.len(),
        elapsed: std::time::Duration::ZERO,
    };
    let n = s.bins;
    let mid = n / 2;
    let t: Vec<f64> = s.log_t.iter().map(|l| l.exp()).collect();
    let w: Vec<f64> = (0..n).map(|z| hat(z, n)).collect();
    let mut curves: [Vec<f64>; 3] = Default::default();
    for c in 0..3 {
        // Start linear: x(z) = z / z_mid.
        let mut x: Vec<f64> = (0..n).map(|z| (z as f64).max(0.5) / mid as f64).collect();
        let mut e = vec![0.0; s.len()];
        for _ in 0..iterations.max(1) {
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
        }
        let counts = s.code_counts(c);
        let mut g: Vec<f64> = x.iter().map(|v| v.max(1e-12).ln()).collect();
        fill_unobserved(&mut g, &counts);
        let before = g.clone();
        make_monotone(&mut g, &counts.iter().map(|&k| k as f64 + 0.1).collect::<Vec<_>>());
        report.monotone_fixes[c] = before.iter().zip(&g).filter(|(a, b)| (*a - *b).abs() > 1e-12).count();
        report.residual_rms[c] = data_residual(s, c, &g, &w);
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
