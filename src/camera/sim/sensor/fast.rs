//! The fast sampler: the sensor chain of [`super`] in the same distribution,
//! at a few nanoseconds a sample.
//!
//! Where the exact sampler ([`SensorParams::sample`]) spends its time: a
//! Box–Muller normal (a logarithm, a square root and a cosine) for the read
//! noise and another for every Poisson draw above 30 e⁻, Knuth's product
//! method (λ + 1 uniforms) below, `powf` in the response curve and three
//! calls to `round`. The fast sampler replaces each by an equivalent:
//!
//! 1. **Steps 5–6 are a table.** After the ADC the signal is an integer
//!    a ∈ {0, …, A}, A = 2^b_adc − 1, and the output code
//!    q(a) = round(f(a/A) · (2^b_out − 1)) depends on a alone, so one table
//!    of A + 1 `u16`, built once per sensor with the exact sampler's own
//!    expression (so equal to it bit for bit), replaces the curve and the
//!    output rounding. The gain acts before the ADC, so one table serves
//!    every gain.
//! 2. **Steps 2–3 are one normal where λ is large.** The exact chain is
//!    e = min(P, W) + σ_r·Z, P ~ Poisson(λ). With λ* = 30
//!    ([`crate::rng::POISSON_NORMAL_LIMIT`], where the exact sampler's own
//!    Poisson switches to the normal approximation P ≈ round(λ + √λ·Z₁)):
//!    - λ < λ*: P is drawn exactly ([`SmallPoisson`]: Poisson(⌊λ⌋) from a
//!      table plus Poisson(λ − ⌊λ⌋) by inversion, two uniforms and a few
//!      table lookups where Knuth's method takes λ + 1 uniforms), plus
//!      σ_r·Z;
//!    - λ* ≤ λ < λ_lo: the exact sampler adds two independent normals,
//!      N(λ, λ) and N(0, σ_r²), and a sum of independent normals is normal,
//!      so e = λ + √(λ + σ_r²)·Z has the same distribution (the exact
//!      sampler's rounding of P adds 1/12 e⁻² of variance, under 0.3% of
//!      λ + σ_r² at λ ≥ 30, and its clip of P at 0 acts with probability
//!      Φ(−√30) < 10⁻⁷). λ_lo = (√(W + 16) − 4)² is where W − λ = 8√λ: below
//!      it P > W has probability under 10⁻¹⁵ (the normal tail beyond 8σ), so
//!      the clip at the full well W never acts;
//!    - λ > λ_hi = (√(W + 16) + 4)², where λ − W = 8√λ: P ≥ W as surely, so
//!      e = W + σ_r·Z;
//!    - between λ_lo and λ_hi, the 8σ band around the well: both normals,
//!      e = min(λ + √λ·Z₁, W) + σ_r·Z₂.
//!
//!    Normals come from the ziggurat ([`Ziggurat`]), one table lookup and one
//!    compare for 99% of draws.
//! 3. **Steps 4–5 are one multiply.** a = ⌊clamp(e·s, 0, A) + ½⌋ with
//!    s = g·A/(0.98 W): round half up, the same as `f64::round` on
//!    non-negative values except at exact ties.
//!
//! So the fast sampler differs from the exact one only in its random draws,
//! not in their distribution; the tests below compare the two per pixel in
//! the mean, variance and third central moment of the codes over a grid of
//! λ, gains, curves and bit depths, within a computed multiple of the Monte
//! Carlo standard error.

use super::SensorParams;
use crate::rng::{Rng, SmallPoisson, Ziggurat, POISSON_NORMAL_LIMIT};

/// The fast sampler of one sensor: its code table and constants.
#[derive(Clone, Debug)]
pub struct FastSensor {
    /// Output code per ADC code; length 2^b_adc, a power of two.
    table: Vec<u16>,
    /// A = 2^b_adc − 1 (also the index mask).
    adc_max: f64,
    mask: usize,
    full_well: f64,
    read_noise: f64,
    read_var: f64,
    /// λ*: below it, exact Poisson.
    poisson_limit: f64,
    /// λ_lo and λ_hi: the 8σ band around the full well.
    well_lo: f64,
    well_hi: f64,
    /// 0.98 W.
    full_scale_e: f64,
}

impl FastSensor {
    /// The table and constants of `s`.
    pub fn new(s: &SensorParams) -> Self {
        let len = 1usize << s.adc_bits;
        let adc_max = (len - 1) as f64;
        let codes = s.max_code() as f64;
        // The exact sampler's steps 5–6 for each integer ADC code.
        let table = (0..len)
            .map(|a| (s.response.forward(a as f64 / adc_max) * codes).round() as u16)
            .collect();
        let root = (s.full_well_e + 16.0).sqrt();
        FastSensor {
            table,
            adc_max,
            mask: len - 1,
            full_well: s.full_well_e,
            read_noise: s.read_noise_e,
            read_var: s.read_noise_e * s.read_noise_e,
            poisson_limit: POISSON_NORMAL_LIMIT,
            well_lo: (root - 4.0).powi(2),
            well_hi: (root + 4.0).powi(2),
            full_scale_e: s.adc_full_scale_e(),
        }
    }

    /// The same sampler with the exact-to-normal switch at `limit` instead
    /// of λ*: for the tests that show a misplaced switch is detected.
    #[cfg(test)]
    pub(crate) fn with_poisson_limit(mut self, limit: f64) -> Self {
        self.poisson_limit = limit;
        self
    }

    /// ADC codes per electron at `gain`: s = g·A/(0.98 W).
    pub fn adc_scale(&self, gain: f64) -> f64 {
        gain * self.adc_max / self.full_scale_e
    }

    /// Output codes `out` for the mean photo-electrons `lambda` of one row
    /// (pixel-major, channel-minor, as frames are), at `gain`, drawing from
    /// `rng`. In passes, so that the arithmetic runs in straight loops the
    /// compiler vectorises, apart from the random draws:
    /// 1. one standard normal z per sample (the ziggurat);
    /// 2. e = λ + √(λ + σ_r²)·z for every sample (the common case);
    /// 3. the samples outside λ* ≤ λ < λ_lo redrawn by their case of the
    ///    module docs, with z as their read noise: near or past the well at
    ///    once; below λ*, first the two uniforms of each Poisson draw, then
    ///    the table lookups in a run of their own;
    /// 4. the ADC and the code table.
    pub fn row(&self, lambda: &[f64], gain: f64, rng: &mut Rng, out: &mut [u16]) {
        let zig = Ziggurat::get();
        let n = lambda.len().min(out.len());
        let (lambda, out) = (&lambda[..n], &mut out[..n]);
        let z: Vec<f64> = (0..n).map(|_| zig.sample(rng)).collect();
        let mut e: Vec<f64> = lambda
            .iter()
            .zip(&z)
            .map(|(&l, &z)| l + (l + self.read_var).sqrt() * z)
            .collect();
        let mut dark = Vec::new();
        for (i, (&l, &z)) in lambda.iter().zip(&z).enumerate() {
            if l < self.poisson_limit {
                let u = rng.uniform();
                dark.push((i, u, rng.uniform()));
            } else if l >= self.well_lo {
                e[i] = self.near_well(l, z, zig, rng);
            }
        }
        let small = SmallPoisson::get();
        for &(i, u, v) in &dark {
            e[i] = small.from_uniforms(lambda[i], u, v).min(self.full_well) + self.read_noise * z[i];
        }
        let scale = self.adc_scale(gain);
        for (code, &e) in out.iter_mut().zip(&e) {
            // max/min (not clamp) so that a NaN reads ADC code 0; the
            // conversion truncates v + ½ ≥ ½, i.e. rounds half up.
            let a = ((e * scale).max(0.0).min(self.adc_max) + 0.5) as i32;
            *code = self.table[a as usize & self.mask];
        }
    }

    /// The code of a sample with no noise at all: its mean photo-electrons
    /// `lambda`, clipped at the full well, through the ADC (rounded half
    /// up) and the code table — the chain of [`FastSensor::row`] with every
    /// draw at zero. The noise-free reference of the GPU sensor.
    pub fn mean_code(&self, lambda: f64, gain: f64) -> u16 {
        let e = lambda.min(self.full_well);
        let a = ((e * self.adc_scale(gain)).max(0.0).min(self.adc_max) + 0.5) as i32;
        self.table[a as usize & self.mask]
    }

    /// The code table: output code per ADC code (length 2^b_adc).
    pub fn table(&self) -> &[u16] {
        &self.table
    }

    /// Electrons for λ ≥ λ_lo, with read noise σ_r·z: past the band the
    /// well is full; in it, the clipped shot noise plus the read noise.
    #[inline]
    fn near_well(&self, lambda: f64, z: f64, zig: &Ziggurat, rng: &mut Rng) -> f64 {
        let read = self.read_noise * z;
        if lambda > self.well_hi {
            self.full_well + read
        } else {
            (lambda + lambda.sqrt() * zig.sample(rng)).min(self.full_well) + read
        }
    }
}

#[cfg(test)]
mod tests;
