//! The camera response curve f: the tone curve between the ADC and the
//! output codes.

use serde::{Deserialize, Serialize};

/// A camera response curve f: [0, 1] → [0, 1], monotone, f(0) = 0, f(1) = 1.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ResponseCurve {
    /// f(x) = x (RAW).
    Linear,
    /// f(x) = x^(1/γ).
    Gamma {
        /// γ.
        gamma: f64,
    },
    /// The sRGB transfer function (IEC 61966-2-1): linear toe 12.92·x below
    /// x = 0.0031308, else 1.055·x^(1/2.4) − 0.055 — what webcams emit.
    /// The default.
    #[default]
    Srgb,
    /// A gamma with a soft shoulder, like a consumer camera's tone curve:
    /// f(x) = (1 + a) · s / (s + a), s = x^(1/γ).
    Film {
        /// γ.
        gamma: f64,
        /// Shoulder a > 0 (smaller = stronger highlight compression).
        shoulder: f64,
    },
}

impl ResponseCurve {
    /// f(x).
    pub fn forward(&self, x: f64) -> f64 {
        let x = x.clamp(0.0, 1.0);
        match *self {
            ResponseCurve::Linear => x,
            ResponseCurve::Srgb => crate::units::srgb_encode(x),
            ResponseCurve::Gamma { gamma } => x.powf(1.0 / gamma),
            ResponseCurve::Film { gamma, shoulder: a } => {
                let s = x.powf(1.0 / gamma);
                (1.0 + a) * s / (s + a)
            }
        }
    }

    /// f⁻¹(y).
    pub fn inverse(&self, y: f64) -> f64 {
        let y = y.clamp(0.0, 1.0);
        match *self {
            ResponseCurve::Linear => y,
            ResponseCurve::Srgb if y <= 0.040_449_936 => y / 12.92,
            ResponseCurve::Srgb => ((y + 0.055) / 1.055).powf(2.4),
            ResponseCurve::Gamma { gamma } => y.powf(gamma),
            ResponseCurve::Film { gamma, shoulder: a } => (a * y / (1.0 + a - y)).powf(gamma),
        }
    }

    /// f'(x), numerically.
    pub fn slope(&self, x: f64) -> f64 {
        let h = 1e-6;
        let (a, b) = ((x - h).max(0.0), (x + h).min(1.0));
        (self.forward(b) - self.forward(a)) / (b - a)
    }

    /// Checks the parameters; returns a message naming the bad one.
    pub fn validate(&self) -> Result<(), String> {
        match *self {
            ResponseCurve::Linear => Ok(()),
            ResponseCurve::Gamma { gamma } | ResponseCurve::Film { gamma, .. } if !(gamma > 0.1 && gamma < 10.0) => {
                Err(format!("gamma = {gamma} must be in (0.1, 10)"))
            }
            ResponseCurve::Film { shoulder, .. } if !(shoulder > 0.0 && shoulder.is_finite()) => {
                Err(format!("shoulder = {shoulder} must be positive"))
            }
            _ => Ok(()),
        }
    }
}
