//! Shared radiance units between the probe camera and the HMD camera.
//!
//! Both photograph the same grey card or colour chart; with the patches'
//! linear RGB p_k (probe camera, `radiance.exr` units) and h_k (HMD camera,
//! its video linearised), fit h ≈ M p by least squares, each output row
//! m_i solving the normal equations (Σ p pᵀ) m_i = Σ p h_i. M is reported
//! as a scale times a matrix of unit luminance gain: s = Y(M·1)/Y(1) with
//! BT.709 luminance, M = s·C. Probe maps and lights are then carried into
//! the HMD's units by M, so virtual objects and video share one radiance
//! space.
//!
//! A grey card (every patch the same chromaticity) cannot fix a 3×3: Σ p pᵀ
//! is then (nearly) rank one. When its condition number exceeds 1e6 the fit
//! falls back to per-channel gains, M = diag(Σ p_c h_c / Σ p_c²).

use std::path::Path;

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use crate::envmap::{LatLongMap, LUMA_709};
use crate::error::Error;

/// h ≈ matrix · p.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ColourTransfer {
    /// Rows of M (probe units → HMD units).
    pub matrix: [[f64; 3]; 3],
    /// Its luminance gain s.
    pub scale: f64,
    /// `full` (a colour chart) or `diagonal` (a grey card).
    pub model: String,
    /// RMS of |h − M p| / |h| over the patches.
    pub rms_relative: f64,
    /// Patches fitted.
    pub patches: usize,
}

fn luma(v: DVec3) -> f64 {
    LUMA_709[0] * v.x + LUMA_709[1] * v.y + LUMA_709[2] * v.z
}

impl ColourTransfer {
    /// Fits the transfer from matched patches (see the module).
    pub fn fit(probe: &[[f64; 3]], hmd: &[[f64; 3]]) -> Result<ColourTransfer, Error> {
        if probe.len() != hmd.len() || probe.is_empty() {
            return Err(Error::invalid(
                "the colour transfer",
                format!(
                    "{} probe patches against {} HMD patches: give the same patches from both",
                    probe.len(),
                    hmd.len()
                ),
            ));
        }
        if probe.iter().chain(hmd).flatten().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::invalid(
                "the colour transfer",
                "patch values must be finite and non-negative",
            ));
        }
        let p: Vec<DVec3> = probe.iter().map(|v| DVec3::from_array(*v)).collect();
        let h: Vec<DVec3> = hmd.iter().map(|v| DVec3::from_array(*v)).collect();
        let ppt = p.iter().fold(DMat3::ZERO, |m, v| m + outer(*v, *v));
        let (m, model) = match inverse_if_conditioned(ppt) {
            Some(inv) if p.len() >= 3 => {
                // Rows m_i = (Σ p pᵀ)⁻¹ Σ p h_i.
                let rows: Vec<DVec3> = (0..3)
                    .map(|i| inv * p.iter().zip(&h).fold(DVec3::ZERO, |s, (pk, hk)| s + *pk * hk[i]))
                    .collect();
                (DMat3::from_cols(rows[0], rows[1], rows[2]).transpose(), "full")
            }
            _ => {
                let gain = |c: usize| {
                    let num: f64 = p.iter().zip(&h).map(|(a, b)| a[c] * b[c]).sum();
                    let den: f64 = p.iter().map(|a| a[c] * a[c]).sum();
                    if den > 0.0 {
                        num / den
                    } else {
                        0.0
                    }
                };
                (DMat3::from_diagonal(DVec3::new(gain(0), gain(1), gain(2))), "diagonal")
            }
        };
        if !m.is_finite() || luma(m * DVec3::ONE) <= 0.0 {
            return Err(Error::invalid(
                "the colour transfer",
                "the patches give no usable fit: photograph a lit grey card or colour chart with both cameras",
            ));
        }
        let rel: Vec<f64> = p
            .iter()
            .zip(&h)
            .filter(|(_, hk)| hk.length() > 0.0)
            .map(|(pk, hk)| ((m * *pk - *hk).length() / hk.length()).powi(2))
            .collect();
        Ok(ColourTransfer {
            matrix: std::array::from_fn(|i| m.row(i).to_array()),
            scale: luma(m * DVec3::ONE),
            model: model.into(),
            rms_relative: (rel.iter().sum::<f64>() / rel.len().max(1) as f64).sqrt(),
            patches: p.len(),
        })
    }

    fn mat(&self) -> DMat3 {
        DMat3::from_cols_array_2d(&self.matrix).transpose()
    }

    /// M·rgb.
    pub fn apply(&self, rgb: [f64; 3]) -> [f64; 3] {
        (self.mat() * DVec3::from_array(rgb)).to_array()
    }

    /// The map in HMD units.
    pub fn apply_map(&self, map: &LatLongMap) -> LatLongMap {
        let m = self.mat();
        LatLongMap::new(
            map.width,
            map.height,
            map.pixels
                .iter()
                .map(|p| {
                    (m * DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                        .as_vec3()
                        .to_array()
                })
                .collect(),
        )
    }

    /// Reads a transfer written by [`ColourTransfer::write`].
    pub fn read(path: &Path) -> Result<ColourTransfer, Error> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io("reading the colour transfer", path, e))?;
        let t: ColourTransfer =
            serde_json::from_str(&text).map_err(|e| Error::bad_input(path, format!("not a colour transfer ({e})")))?;
        if !t.mat().is_finite() {
            return Err(Error::bad_input(path, "the matrix is not finite"));
        }
        Ok(t)
    }

    /// Writes it as JSON, atomically.
    pub fn write(&self, path: &Path) -> Result<(), Error> {
        let json = serde_json::to_string_pretty(self).unwrap_or_default();
        crate::io::atomic::write_atomic(path, json.as_bytes())
    }
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// The inverse when the condition number (Frobenius norms) is below 1e6.
fn inverse_if_conditioned(m: DMat3) -> Option<DMat3> {
    let norm = |m: DMat3| (m.x_axis.length_squared() + m.y_axis.length_squared() + m.z_axis.length_squared()).sqrt();
    if m.determinant().abs() <= f64::MIN_POSITIVE {
        return None;
    }
    let inv = m.inverse();
    (inv.is_finite() && norm(m) * norm(inv) < 1e6).then_some(inv)
}

/// Reads patch means from a CSV of `r,g,b` rows (a header row is skipped).
pub fn read_patches(path: &Path) -> Result<Vec<[f64; 3]>, Error> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("reading patches", path, e))?;
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (k == 0 && line.chars().any(|c| c.is_ascii_alphabetic())) {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| Error::bad_input(path, format!("line {}: {e}: expected r,g,b", k + 1)))?;
        let [r, g, b] = v[..] else {
            return Err(Error::bad_input(
                path,
                format!("line {}: expected three values r,g,b", k + 1),
            ));
        };
        out.push([r, g, b]);
    }
    Ok(out)
}
