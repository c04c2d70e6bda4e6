//! The simulated sensor: radiance → electrons → codes.
//!
//! For each pixel and channel c (a three-channel sensor, no mosaic):
//! 1. mean electrons λ = L · t · T · S_c · (2.4/N)² · v(x, y) · φ, with L the
//!    scene radiance (scene units), t the exposure, T the ND transmission,
//!    S_c the sensitivity in e⁻ per (scene unit · s) at f/2.4, v the
//!    vignetting and φ the mains-flicker factor of this frame;
//! 2. photo-electrons e ~ Poisson(λ), clipped at the full well W;
//! 3. read noise: e + σ_r · N(0, 1) (electrons, referred to the input);
//! 4. analogue gain g and normalisation to the ADC's full scale, set at 98%
//!    of the full well (as real cameras put their white level just below
//!    saturation, so that a full pixel reads full scale despite read noise):
//!    x = g · e / (0.98 W), clipped to [0, 1];
//! 5. ADC: a = round(x · (2^b_adc − 1));
//! 6. the camera's response curve f (default: sRGB) and output quantisation:
//!    code = round(f(a / (2^b_adc − 1)) · (2^b_out − 1)).
//!
//! So the code-domain variance of a flat patch is, to first order,
//! (f'(x) · (2^b_out − 1))² · (g/(0.98 W))² · (λ + σ_r²) plus quantisation terms.
//!
//! Two samplers draw this chain ([`SensorModel`]): [`SensorParams::sample`]
//! follows it step by step (the reference, `model = "exact"`), and
//! [`fast::FastSensor`] draws the same distribution with a table for steps
//! 5–6 and one normal for steps 2–3 where λ is large (the default,
//! `model = "fast"`); its module gives the maths and the tests that hold the
//! two together.

use serde::{Deserialize, Serialize};

use crate::rng::Rng;

pub mod fast;
mod response;

pub use response::ResponseCurve;

/// Which sampler draws the sensor chain.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorModel {
    /// The same distribution, fast enough for live frames
    /// ([`fast::FastSensor`]). The default.
    #[default]
    Fast,
    /// Every step drawn as written ([`SensorParams::sample`]): the reference.
    Exact,
}

/// Sensor parameters. Defaults are the documented "default sensor profile".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorParams {
    /// Full-well capacity, electrons.
    pub full_well_e: f64,
    /// Read noise, electrons RMS.
    pub read_noise_e: f64,
    /// ADC bits.
    pub adc_bits: u8,
    /// Output bits (8, 10, 12 or 16).
    pub output_bits: u8,
    /// Electrons per (scene radiance unit · second) at f/2.4, gain 1, per channel.
    pub sensitivity_e: [f64; 3],
    /// Tone curve.
    pub response: ResponseCurve,
    /// Vignetting strength: v = 1 − s·(1 − cos⁴θ); 0 = none.
    pub vignetting: f64,
    /// f-number of the lens.
    pub f_number: f64,
    /// The sampler: `fast` (default) or `exact` (the reference).
    pub model: SensorModel,
    /// In-camera processing that varies with exposure, as real cameras'
    /// does (the reason real brackets disagree with one curve): each
    /// frame's codes are raised to the power 1 + k·log₁₀(t / 0.1 s), k this
    /// value, after the tone curve. 0 (the default): one curve for every
    /// frame.
    pub exposure_tone: f64,
}

impl Default for SensorParams {
    fn default() -> Self {
        SensorParams {
            full_well_e: 12_000.0,
            read_noise_e: 4.0,
            adc_bits: 12,
            output_bits: 8,
            sensitivity_e: [48_000.0, 54_000.0, 42_000.0],
            response: ResponseCurve::default(),
            vignetting: 0.0,
            f_number: crate::units::PAPER_F_NUMBER,
            model: SensorModel::default(),
            exposure_tone: 0.0,
        }
    }
}

impl SensorParams {
    /// Checks ranges; the error names the key (relative to `[sim.sensor]`).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(self.full_well_e >= 100.0 && self.full_well_e.is_finite()) {
            return Err((
                "full_well_e",
                format!("{} must be at least 100 electrons", self.full_well_e),
            ));
        }
        if !(self.read_noise_e >= 0.0 && self.read_noise_e < self.full_well_e) {
            return Err((
                "read_noise_e",
                format!("{} must be in [0, full_well_e)", self.read_noise_e),
            ));
        }
        if !(8..=16).contains(&self.adc_bits) {
            return Err(("adc_bits", format!("{} must be 8..=16", self.adc_bits)));
        }
        if ![8, 10, 12, 16].contains(&self.output_bits) {
            return Err(("output_bits", format!("{} must be 8, 10, 12 or 16", self.output_bits)));
        }
        if self.sensitivity_e.iter().any(|s| !(*s > 0.0 && s.is_finite())) {
            return Err(("sensitivity_e", "every channel must be positive".into()));
        }
        if !(0.0..=1.0).contains(&self.vignetting) {
            return Err(("vignetting", format!("{} must be in [0, 1]", self.vignetting)));
        }
        if !(self.exposure_tone.abs() <= 0.2) {
            return Err((
                "exposure_tone",
                format!(
                    "{} must be in [−0.2, 0.2] (the exponent's change per decade of exposure)",
                    self.exposure_tone
                ),
            ));
        }
        if !(self.f_number >= 0.5 && self.f_number <= 64.0) {
            return Err(("f_number", format!("{} must be in [0.5, 64]", self.f_number)));
        }
        self.response.validate().map_err(|m| ("response", m))
    }

    /// Mean photo-electrons for radiance `l` in channel `c`, before clipping.
    pub fn mean_electrons(&self, l: f64, c: usize, exposure_s: f64, transmission: f64) -> f64 {
        let aperture = (crate::units::PAPER_F_NUMBER / self.f_number).powi(2);
        l * exposure_s * transmission * self.sensitivity_e[c] * aperture
    }

    /// The in-camera processing of a frame exposed `exposure_s`
    /// ([`Self::exposure_tone`]) as a table from code to code; `None` when
    /// there is none.
    pub fn exposure_tone_table(&self, exposure_s: f64) -> Option<Vec<u16>> {
        if self.exposure_tone == 0.0 {
            return None;
        }
        let p = (1.0 + self.exposure_tone * (exposure_s.max(1e-9) / 0.1).log10()).clamp(0.25, 4.0);
        let max = self.max_code() as f64;
        Some(
            (0..=self.max_code())
                .map(|z| (max * (z as f64 / max).powf(p)).round() as u16)
                .collect(),
        )
    }

    /// Electrons (at gain 1) that reach the ADC's full scale: 0.98 W.
    pub fn adc_full_scale_e(&self) -> f64 {
        0.98 * self.full_well_e
    }

    /// Largest output code.
    pub fn max_code(&self) -> u16 {
        ((1u32 << self.output_bits) - 1) as u16
    }

    /// The photon-noise floor of a radiance estimate: the smallest relative
    /// standard deviation that any unbiased estimate of radiance `l` in
    /// channel `c` can have from frames `(exposure_s, transmission, gain)`
    /// of this sensor, or `None` if every frame clips.
    ///
    /// Frame j's photo-electron count is Poisson with mean λ_j = l·k_j
    /// (k_j from [`Self::mean_electrons`]), whose Fisher information about l
    /// is k_j²/λ_j = k_j/l. Read noise, ADC and output quantisation and the
    /// response curve only process that count further, so they cannot add
    /// information (the data-processing inequality), and the frames are
    /// independent, so informations add: I(l) = Σ k_j / l over the frames that
    /// do not clip (λ_j below the ADC's full scale, 0.98 W / gain). The
    /// Cramér–Rao bound then gives var l̂ ≥ 1/I, i.e. a relative standard
    /// deviation of 1/√(Σ λ_j): one over the square root of the photo-electrons
    /// collected. (A frame near its clip level carries a little less than this
    /// and one just above it a little more than nothing, so the floor holds to
    /// within that sliver.)
    pub fn photon_noise_floor(&self, l: f64, c: usize, frames: &[(f64, f64, f64)]) -> Option<f64> {
        let electrons: f64 = self.unclipped(l, c, frames).map(|(_, lambda, _)| lambda).sum();
        (electrons > 0.0).then(|| 1.0 / electrons.sqrt())
    }

    /// The frames `(exposure_s, transmission, gain)` in which radiance `l`
    /// does not clip (λ below the ADC's full scale, 0.98 W / gain), as
    /// (k = electrons per unit radiance, λ = l·k, electrons at full scale).
    /// The floors below sum over these.
    fn unclipped<'a>(
        &'a self,
        l: f64,
        c: usize,
        frames: &'a [(f64, f64, f64)],
    ) -> impl Iterator<Item = (f64, f64, f64)> + 'a {
        frames.iter().filter_map(move |&(t, tr, g)| {
            let k = self.mean_electrons(1.0, c, t, tr);
            let full = self.adc_full_scale_e() / g;
            (l * k < full).then_some((k, l * k, full))
        })
    }

    /// The noise-model floor: the relative standard deviation of the best
    /// *linear* unbiased combination of the frames' codes, i.e. an
    /// inverse-variance merge that knows the true curve and weights each frame
    /// by its variance at the true radiance (the oracle version of
    /// [`crate::hdr::merge`]'s weights). In electrons, frame j contributes
    /// var_j = λ_j + σ_r² + (Δ_adc² + Δ_out²)/12, the shot, read and
    /// quantisation terms (Δ: the electrons one ADC step and one output code
    /// span at λ_j, through the curve's inverse), so the estimate of l from it
    /// has variance var_j / k_j² and the combination 1 / Σ_j k_j² / var_j over
    /// the frames that do not clip. It is at or above
    /// [`Self::photon_noise_floor`]; with many short 8-bit frames (a webcam
    /// stacking frames for a long stop) read noise and quantisation put it
    /// well above. `None` if every frame clips.
    pub fn noise_model_floor(&self, l: f64, c: usize, frames: &[(f64, f64, f64)]) -> Option<f64> {
        let adc_steps = ((1u32 << self.adc_bits) - 1) as f64;
        let codes = self.max_code() as f64;
        let info: f64 = self
            .unclipped(l, c, frames)
            .map(|(k, lambda, full)| {
                // Electrons at (fractional) output code z, through the curve's inverse.
                let electrons = |z: f64| self.response.inverse(z / codes) * full;
                let z = self.response.forward(lambda / full) * codes;
                let d_out = electrons((z + 0.5).min(codes)) - electrons((z - 0.5).max(0.0));
                let d_adc = full / adc_steps;
                let var = lambda + self.read_noise_e.powi(2) + (d_adc * d_adc + d_out * d_out) / 12.0;
                k * k / var
            })
            .sum();
        (info > 0.0).then(|| 1.0 / (info.sqrt() * l))
    }

    /// Converts one sample: mean electrons λ → an output code, drawing noise from `rng`.
    #[inline]
    pub fn sample(&self, lambda: f64, gain: f64, rng: &mut Rng) -> u16 {
        let e = rng.poisson(lambda).min(self.full_well_e) + self.read_noise_e * rng.normal();
        let x = (e * gain / self.adc_full_scale_e()).clamp(0.0, 1.0);
        let adc_max = ((1u32 << self.adc_bits) - 1) as f64;
        let a = (x * adc_max).round() / adc_max;
        (self.response.forward(a) * self.max_code() as f64).round() as u16
    }
}

#[cfg(test)]
mod tests;
