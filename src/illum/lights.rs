//! Lights from a lat-long radiance map: Debevec's median cut (the whole map
//! as 2^k lights of equal energy) and the *dominant* lights (a sun, bright
//! windows), extracted and subtracted so the rest can go to SH.
//!
//! Quantities (DESIGN.md, "Lights file"): a [`Light`]'s `irradiance` is
//! Σ L·dω over its texels (map radiance × sr), `direction` points towards
//! it, `solid_angle` is Σ dω. Texel (i, j) has solid angle
//! dω_j = (2π/W)(cos θ_j − cos θ_{j+1}) ([`LatLongMap::texel_solid_angle`])
//! and direction ω_ij at its centre ([`crate::envmap::texel_center_uv`],
//! [`crate::envmap::latlong_uv_to_dir`]); both come from the map's walk,
//! [`Texels`].
//! Energy is luminance Y = 0.2126 R + 0.7152 G + 0.0722 B (ITU-R BT.709)
//! times dω. All sums are f64. Non-finite channels count as 0 everywhere and
//! are left untouched in the residual; a map whose `pixels` do not hold
//! W×H texels gives no lights (a warning is logged, nothing panics).
//!
//! - [`median_cut`] (`median_cut`): Debevec's median cut;
//! - [`extract_dominant`] (`dominant`): the dominant lights and the residual;
//! - here: the [`Light`] type, `lights.json`, and the irradiance of lights.

use std::f64::consts::PI;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::envmap::{LatLongMap, Texels};
use crate::error::{Error, Result};

mod dominant;
mod median_cut;

pub use dominant::{extract_dominant, Extraction};

/// One texel of a light as it was taken out of the map: the texel's centre
/// direction and what was subtracted there times its solid angle, s·dω
/// (RGB). A light's emitters sum to its `irradiance`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Emitter {
    /// Unit direction of the texel's centre (world frame).
    pub dir: DVec3,
    /// s·dω per channel (map radiance × sr).
    pub power: [f64; 3],
}
pub use median_cut::median_cut;

/// BT.709 luminance weights.
use crate::envmap::LUMA_709 as LUMA;

/// One light of `lights.json`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// Unit vector, world frame, pointing *towards* the light.
    pub direction: [f64; 3],
    /// RGB Σ L·dω over the light's texels (map radiance × sr). A white
    /// Lambertian surface facing the light reflects irradiance/π.
    pub irradiance: [f64; 3],
    /// Solid angle of the light's texels (sr).
    pub solid_angle: f64,
}

impl Light {
    /// Checks a light: finite values, a unit direction (to 1e-4),
    /// 0 ≤ solid angle ≤ 4π.
    pub fn validate(&self) -> Result<()> {
        match self.problem() {
            None => Ok(()),
            Some(detail) => Err(Error::invalid("the light", detail)),
        }
    }

    /// What is wrong with the light, if anything ([`Light::validate`]).
    fn problem(&self) -> Option<String> {
        let d = DVec3::from_array(self.direction);
        let finite = d.is_finite() && self.irradiance.iter().all(|x| x.is_finite());
        if !finite {
            Some("light has a non-finite direction or irradiance".to_string())
        } else if !((d.length() - 1.0).abs() <= 1e-4) {
            Some(format!(
                "light direction {:?} is not a unit vector (length {})",
                self.direction,
                d.length()
            ))
        } else if !(0.0..=4.0 * PI + 1e-9).contains(&self.solid_angle) {
            Some(format!("light solid_angle {} sr is outside [0, 4π]", self.solid_angle))
        } else {
            None
        }
    }
}

/// Reads `lights.json` (`{"lights": [...]}`), checking every light.
pub fn read_lights(path: &std::path::Path) -> Result<Vec<Light>> {
    #[derive(Deserialize)]
    struct File {
        lights: Vec<Light>,
    }
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("reading the lights", path, e))?;
    let f: File = serde_json::from_str(&text)
        .map_err(|e| Error::bad_input(path, format!("not a lights file ({e}): expected {{\"lights\": [...]}}")))?;
    for (i, l) in f.lights.iter().enumerate() {
        if let Some(detail) = l.problem() {
            return Err(Error::bad_input(path, format!("lights[{i}]: {detail}")));
        }
    }
    Ok(f.lights)
}

/// `dir`'s `lights.json`, or no lights when it has none (the budget needed
/// none, or an older capture).
pub fn read_lights_in(dir: &std::path::Path) -> Result<Vec<Light>> {
    let path = dir.join("lights.json");
    if path.exists() {
        read_lights(&path)
    } else {
        Ok(Vec::new())
    }
}

fn luminance(c: [f64; 3]) -> f64 {
    LUMA[0] * c[0] + LUMA[1] * c[1] + LUMA[2] * c[2]
}

/// A texel's radiance in f64, non-finite channels as 0.
fn texel(p: [f32; 3]) -> [f64; 3] {
    p.map(|x| if x.is_finite() { x as f64 } else { 0.0 })
}

/// W, H and the walk over the map's texels, or None (logged) if `pixels` are
/// not W×H texels.
fn map_shape<'a>(map: &'a LatLongMap, caller: &str) -> Option<(usize, usize, Texels<'a>)> {
    let (w, h) = (map.width as usize, map.height as usize);
    if w == 0 || h == 0 || w.checked_mul(h) != Some(map.pixels.len()) {
        tracing::warn!(
            "{caller}: lat-long map is {}x{} but holds {} texels; no lights",
            map.width,
            map.height,
            map.pixels.len()
        );
        return None;
    }
    Some((w, h, map.texels()))
}

/// Irradiance at a surface with unit normal n from `lights`, each taken as a
/// point at its direction ω: E = Σ irradiance × max(0, n·ω).
///
/// Accuracy. Where all of a light's texels are above the horizon of n the
/// clamp is inactive and the exact E = Σ L max(0, n·ω') dω' = n·Σ L ω' dω'
/// is linear in n; the point model replaces the vector Σ L ω' dω' by
/// (Σ L dω') ω̂, so it is high by the factor 1/|mean direction|, the same at
/// every such normal. For a uniform disc (spherical cap) of angular radius
/// α and solid angle Ω = 2π(1 − cos α), that holds for n·ω ≥ sin α and
/// n·∫ω' dω' = (n·ω) π sin²α = Ω (n·ω)(1 − Ω/4π): the point model is exact
/// to a relative Ω/(4π) (2e-5 for a 0.5° sun, 7e-4 for a 3° disc), not
/// exactly exact. Near the horizon (|n·ω| < sin α) part of the disc is below
/// it and the clamp matters: the true E is larger than this, and still > 0
/// for n·ω ≤ 0 where this gives 0 (at n·ω = 0 the truth is about
/// 2α/(3π) × irradiance for a small disc). Large lights (median-cut regions)
/// have a wide such band and a shorter mean direction.
///
/// Measured on `sunrise` (a 1° region around a sun 8° above the horizon):
/// across the sun's terminator this point model puts E/π at 0.0004 where the
/// brute force gives 0.0033, 3.6% of the ground's irradiance there, so the
/// diffuse map adds lights back with [`irradiance_from_emitters`] (their own
/// texels, exact) and the point model serves only where a renderer needs a
/// point (shadows).
pub fn irradiance_from_lights(lights: &[Light], normal: DVec3) -> [f64; 3] {
    let mut e = [0.0; 3];
    for l in lights {
        let c = normal.dot(DVec3::from_array(l.direction)).max(0.0);
        for k in 0..3 {
            e[k] += l.irradiance[k] * c;
        }
    }
    e
}

/// Irradiance at unit normal n from lights given by their own texels
/// ([`Emitter`]): E = Σ power × max(0, n·dir), the brute force over exactly
/// what was taken out of the map, so it is right across the horizon and the
/// terminator, where [`irradiance_from_lights`]' point model is not.
pub fn irradiance_from_emitters(emitters: &[Emitter], normal: DVec3) -> [f64; 3] {
    let mut e = [0.0; 3];
    for t in emitters {
        let c = normal.dot(t.dir).max(0.0);
        if c > 0.0 {
            for k in 0..3 {
                e[k] += t.power[k] * c;
            }
        }
    }
    e
}

#[cfg(test)]
mod tests;
