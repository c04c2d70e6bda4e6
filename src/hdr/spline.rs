//! A parametric response for deep codes: g = ln X as a uniform cubic
//! B-spline in u = ln(z / z_max), fitted to the exposure ratios and
//! evaluated at every code.
//!
//! Debevec–Malik's free-form curve has one unknown per code (or per bin of
//! 64 codes at 16 bits): 2000 samples × 5 frames leave each of 1024 bins
//! about ten observations, and the curve ripples by ±1% between them. A
//! smooth curve with a few parameters is what such data can support
//! (Mitsunaga & Nayar, "Radiometric self calibration", CVPR 1999, fit a
//! polynomial; Grossberg & Nayar, "Modeling the space of camera response
//! functions", PAMI 2004, a basis). Here the basis is a cubic B-spline in
//! u over the codes the data cover, with `intervals` equal intervals in u
//! (de Boor, *A Practical Guide to Splines*, ch. IX), because in u the
//! common curves are lines: a linear sensor is g = u, a gamma-γ curve is
//! g = γu, and a spline reproduces every line exactly, so those two carry
//! no model error at all. sRGB's toe and shoulder bend smoothly in u.
//!
//! The fit is Debevec–Malik's objective with the spline's coefficients as
//! unknowns: Σ_ij w_ij [g(z_ij) − ln E_i − ln Δt_j]², ln E_i eliminated per
//! sample (the Schur complement, as in [`super::debevec`]), so the normal
//! system has only `intervals + 3` unknowns. The constant (a shift of every
//! coefficient) is what ln E leaves free; g(z_mid) = 0 pins it. A weak
//! penalty on the coefficients' second differences fills intervals the data
//! miss; it costs a line nothing. Outside the covered codes the curve goes
//! on as a line in u with its end slope (its local gamma). The first pass
//! weights observations by the hat, the second by their inverse variance
//! under the noise model at their own code (the shot, read and code
//! quantisation noise of x = exp(g(z) − g(z_max))).

use super::debevec::Weighting;
use super::samples::Samples;
use crate::linalg::{cholesky, cholesky_solve, condition_estimate};

/// The intervals the model choice tries ([`super::choose`]).
pub const INTERVALS: [usize; 7] = [1, 2, 4, 8, 16, 32, 64];

/// Weight of the curvature penalty ∫ g''(u)² du, relative to the data's
/// mean diagonal. Exposure ratios that are all powers of one ratio r leave
/// any component periodic in u with period ln r unobservable (Grossberg &
/// Nayar's ambiguity): a spline fine enough to draw it would draw whatever
/// the codes' rounding favours, so the penalty must hold it flat. It costs a
/// line nothing.
pub const SMOOTHING: f64 = 1e-3;

/// A cubic B-spline in u = ln(max(z, ½) / z_max) on equal intervals over
/// [u0, u1], linear in u outside.
#[derive(Clone, Debug)]
pub struct Spline {
    u0: f64,
    u1: f64,
    intervals: usize,
    /// `intervals + 3` coefficients.
    pub coef: Vec<f64>,
}

/// u for code `z` of a curve with `zmax` the top code.
pub fn u_of(z: f64, zmax: f64) -> f64 {
    (z.max(0.5) / zmax).ln()
}

impl Spline {
    /// The four nonzero basis values at u and the first coefficient they
    /// multiply. Outside [u0, u1] the row is the end's value plus
    /// (u − end) × the end's derivative: a line.
    fn row(&self, u: f64) -> (usize, [f64; 4]) {
        let m = self.intervals;
        let h = (self.u1 - self.u0) / m as f64;
        let s = (u - self.u0) / h;
        let (k, t, beyond) = if s < 0.0 {
            (0, 0.0, s * h)
        } else if s >= m as f64 {
            (m - 1, 1.0, (s - m as f64) * h)
        } else {
            let k = (s.floor() as usize).min(m - 1);
            (k, s - k as f64, 0.0)
        };
        let t2 = t * t;
        let t3 = t2 * t;
        let mut b = [
            (1.0 - t).powi(3) / 6.0,
            (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0,
            (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0,
            t3 / 6.0,
        ];
        if beyond != 0.0 {
            // d/du = (d/dt) / h.
            let d = [
                -(1.0 - t).powi(2) / 2.0,
                (3.0 * t2 - 4.0 * t) / 2.0,
                (-3.0 * t2 + 2.0 * t + 1.0) / 2.0,
                t2 / 2.0,
            ];
            for (bi, di) in b.iter_mut().zip(d) {
                *bi += beyond * di / h;
            }
        }
        (k, b)
    }

    /// g at u.
    pub fn at(&self, u: f64) -> f64 {
        let (k, b) = self.row(u);
        (0..4).map(|i| b[i] * self.coef[k + i]).sum()
    }

    /// dg/du at u (the local gamma), by central difference of [`Self::at`].
    pub fn slope(&self, u: f64) -> f64 {
        let e = 1e-4;
        (self.at(u + e) - self.at(u - e)) / (2.0 * e)
    }

    /// g at every code of a `bits`-bit curve, pinned at g(z_mid) = 0.
    pub fn curve(&self, bits: u8) -> Vec<f64> {
        let n = 1usize << bits;
        let zmax = (n - 1) as f64;
        let mid = self.at(u_of((n / 2) as f64, zmax));
        (0..n).map(|z| self.at(u_of(z as f64, zmax)) - mid).collect()
    }
}

/// One channel's spline fit: the curve, its weighted RMS residual (ln) and
/// the normal system's condition number.
pub struct SplineFit {
    /// The spline.
    pub spline: Spline,
    /// Weighted RMS residual, ln units.
    pub residual: f64,
    /// Condition-number estimate of the normal matrix.
    pub condition: f64,
}

/// One usable observation: its code, u, ln Δt and the frames averaged in it.
#[derive(Clone, Copy, Debug)]
pub struct Obs {
    /// The code (a mean, for repeated frames).
    pub z: f64,
    /// u = ln(z / z_max).
    pub u: f64,
    /// ln Δt.
    pub y: f64,
    /// Frames averaged (an average of k has 1/k of the variance).
    pub k: f64,
}

/// One channel's usable observations, per sample (a sample with fewer than
/// two is empty), and the u range they cover: prepared once, for every fit
/// and fold. Black and clipped codes carry no ratio and are left out
/// ([`Samples::usable`]).
pub struct Observations {
    /// Per sample.
    pub samples: Vec<Vec<Obs>>,
    /// Covered u range.
    pub u0: f64,
    /// Covered u range.
    pub u1: f64,
    bits: u8,
    step: f64,
}

impl Observations {
    /// Channel `c`'s observations; `None` if no sample has two.
    pub fn of(s: &Samples, c: usize) -> Option<Observations> {
        let zmax = ((1u32 << s.bits) - 1) as f64;
        let (mut u0, mut u1) = (f64::INFINITY, f64::NEG_INFINITY);
        let samples: Vec<Vec<Obs>> = (0..s.len())
            .map(|i| {
                let o: Vec<Obs> = (0..s.frames())
                    .map(|j| (j, s.code(i, j, c)))
                    .filter(|&(_, z)| s.usable(z))
                    .map(|(j, z)| Obs {
                        z,
                        u: u_of(z, zmax),
                        y: s.log_t[j],
                        k: s.repeats[j] as f64,
                    })
                    .collect();
                if o.len() < 2 {
                    return Vec::new();
                }
                for x in &o {
                    u0 = u0.min(x.u);
                    u1 = u1.max(x.u);
                }
                o
            })
            .collect();
        (u1 > u0).then_some(Observations {
            samples,
            u0,
            u1,
            bits: s.bits,
            step: f64::from(s.step),
        })
    }

    /// Hat weights for every observation.
    pub fn hat(&self) -> Vec<Vec<f64>> {
        self.weigh(&|o| hat_weight(o.z, self.bits))
    }

    /// `w(o) · k` for every observation.
    pub fn weigh(&self, w: &dyn Fn(&Obs) -> f64) -> Vec<Vec<f64>> {
        self.samples
            .iter()
            .map(|v| v.iter().map(|o| w(o) * o.k).collect())
            .collect()
    }

    /// The noise model's inverse variance of g at every observation, with
    /// the exposure x = exp(g(z) − g(z_max)) from `sp`: shot noise x/W, read
    /// noise (σ_r/W)² and the quantum of one step of the data's codes (16
    /// codes for 12 bits left-aligned in 16), var g = var x / x².
    pub fn noise(&self, sp: &Spline, full_well_e: f64, read_noise_e: f64) -> Vec<Vec<f64>> {
        let top = sp.at(0.0);
        self.weigh(&|o| {
            let x = (sp.at(o.u) - top).exp();
            // dx/dz = x · dg/du · du/dz, du/dz = 1/z.
            let dx = x * sp.slope(o.u).max(0.0) / o.z.max(0.5) * self.step;
            let var_x = x / full_well_e + (read_noise_e / full_well_e).powi(2) + dx * dx / 12.0;
            x * x / var_x
        })
    }
}

/// Debevec's hat on the code, for any depth: min(z, z_max − z) / z_max.
pub fn hat_weight(z: f64, bits: u8) -> f64 {
    let zmax = ((1u32 << bits) - 1) as f64;
    z.min(zmax - z).max(0.0) / zmax
}

/// Fits channel `c` of `s` with `intervals` intervals on every sample, with
/// weights `weighting`: a hat pass, then for [`Weighting::Noise`] a noise
/// pass on the first curve.
pub fn fit(s: &Samples, c: usize, intervals: usize, weighting: Weighting) -> Option<SplineFit> {
    let obs = Observations::of(s, c)?;
    let first = solve(&obs, &obs.hat(), intervals, &|_| true, true)?;
    let Weighting::Noise {
        full_well_e,
        read_noise_e,
    } = weighting
    else {
        return Some(first);
    };
    solve(
        &obs,
        &obs.noise(&first.spline, full_well_e, read_noise_e),
        intervals,
        &|_| true,
        true,
    )
}

/// One weighted solve (the module's objective) over the samples `subset`
/// admits, with weights `w` per observation; the residual only if asked.
pub fn solve(
    obs: &Observations,
    w: &[Vec<f64>],
    intervals: usize,
    subset: &dyn Fn(usize) -> bool,
    with_residual: bool,
) -> Option<SplineFit> {
    let p = intervals + 3;
    let mut spline = Spline {
        u0: obs.u0,
        u1: obs.u1,
        intervals,
        coef: vec![0.0; p],
    };
    let mut a = vec![0.0f64; p * p];
    let mut b = vec![0.0f64; p];
    let mut used = 0usize;
    let mut swa = vec![0.0f64; p];
    for (i, (os, ws)) in obs.samples.iter().zip(w).enumerate() {
        if os.is_empty() || !subset(i) {
            continue;
        }
        used += os.len();
        // Σ w a (dense over p: p is small) and Σ w y, for the Schur term.
        let (mut lo, mut hi) = (p, 0);
        let (mut sw, mut swy) = (0.0, 0.0);
        for (o, &wt) in os.iter().zip(ws) {
            let (k, r) = spline.row(o.u);
            lo = lo.min(k);
            hi = hi.max(k + 4);
            for x in 0..4 {
                b[k + x] += wt * r[x] * o.y;
                swa[k + x] += wt * r[x];
                for q in 0..4 {
                    a[(k + x) * p + k + q] += wt * r[x] * r[q];
                }
            }
            sw += wt;
            swy += wt * o.y;
        }
        if sw > 0.0 {
            for x in lo..hi {
                b[x] -= swa[x] * swy / sw;
                for q in lo..hi {
                    a[x * p + q] -= swa[x] * swa[q] / sw;
                }
            }
        }
        swa[lo.min(p)..hi].iter_mut().for_each(|v| *v = 0.0);
    }
    if used == 0 {
        return None;
    }
    let scale = (0..p).map(|k| a[k * p + k]).sum::<f64>() / p as f64;
    if !(scale > 0.0) {
        return None;
    }
    // ∫ g''² du ≈ Σ (Δ²c)² / h³ (zero on a line).
    let h = (obs.u1 - obs.u0) / intervals as f64;
    let lam = SMOOTHING * scale / h.powi(3);
    for k in 0..p.saturating_sub(2) {
        let d = [(k, 1.0), (k + 1, -2.0), (k + 2, 1.0)];
        for &(x, dx) in &d {
            for &(q, dq) in &d {
                a[x * p + q] += lam * dx * dq;
            }
        }
    }
    // g(z_mid) = 0: ln E leaves the constant free (a shift of every
    // coefficient changes no residual); a rank-one term at z_mid fixes it.
    let zmax = ((1u32 << obs.bits) - 1) as f64;
    let (k, r) = spline.row(u_of(((1u32 << obs.bits) / 2) as f64, zmax));
    for x in 0..4 {
        for q in 0..4 {
            a[(k + x) * p + k + q] += scale * r[x] * r[q];
        }
    }
    let l = cholesky(&a, p)?;
    spline.coef = cholesky_solve(&l, p, &b);
    if !with_residual {
        return Some(SplineFit {
            spline,
            residual: f64::NAN,
            condition: f64::NAN,
        });
    }
    let condition = condition_estimate(&a, &l, p);
    let (mut num, mut den) = (0.0, 0.0);
    for (os, ws) in obs.samples.iter().zip(w) {
        if let Some((e, d)) = sample_error(os, ws, &|u| spline.at(u)) {
            num += e;
            den += d;
        }
    }
    let residual = if den > 0.0 { (num / den).sqrt() } else { f64::NAN };
    Some(SplineFit {
        spline,
        residual,
        condition,
    })
}

/// One sample's weighted squared residual under the curve `g` (a function
/// of u) and its weight: Σ w (g(u) − ln Δt − ln E)², ln E the weighted mean;
/// `None` with fewer than two weighted observations.
pub fn sample_error(os: &[Obs], ws: &[f64], g: &dyn Fn(f64) -> f64) -> Option<(f64, f64)> {
    let v: Vec<(f64, f64)> = os
        .iter()
        .zip(ws)
        .filter(|(_, &w)| w > 0.0)
        .map(|(o, &w)| (w, g(o.u) - o.y))
        .collect();
    if v.len() < 2 {
        return None;
    }
    let sw: f64 = v.iter().map(|t| t.0).sum();
    let mean = v.iter().map(|t| t.0 * t.1).sum::<f64>() / sw;
    Some((v.iter().map(|t| t.0 * (t.1 - mean).powi(2)).sum(), sw))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_in_u_is_exact_outside_the_knots_too() {
        let sp = Spline {
            u0: -5.0,
            u1: -1.0,
            intervals: 3,
            // Coefficients on a line reproduce the line: g = 2u + 1.
            coef: (0..6)
                .map(|k| 2.0 * (-5.0 + (k as f64 - 1.0) * 4.0 / 3.0) + 1.0)
                .collect(),
        };
        for u in [-9.0, -5.0, -4.2, -2.5, -1.0, 0.0, 0.7] {
            assert!((sp.at(u) - (2.0 * u + 1.0)).abs() < 1e-12, "{u}: {}", sp.at(u));
        }
    }

    #[test]
    fn basis_sums_to_one_inside() {
        let sp = Spline {
            u0: 0.0,
            u1: 1.0,
            intervals: 4,
            coef: vec![1.0; 7],
        };
        for u in [0.0, 0.1, 0.37, 0.5, 0.99, 1.0] {
            assert!((sp.at(u) - 1.0).abs() < 1e-12);
        }
    }
}
