//! The error of a diffuse map as a viewer sees it: two figures, measured at
//! a grid of normals against the brute-force irradiance.
//!
//! For the approximate irradiance a_c(n) and the reference r_c(n), channel
//! c ∈ {R, G, B}, at the texel centres n of a lat-long grid of normals (Δω
//! each texel's exact solid angle, from the map's walk), with
//! Ē_c = Σ Δω r_c / Σ Δω the channel's mean irradiance over the sphere and
//! Ē = (Ē_R + Ē_G + Ē_B)/3:
//!
//! - **rms_over_mean** = √(Σ_n Σ_c Δω (a_c − r_c)² / (3 Σ Δω)) / Ē: the RMS
//!   error over the sphere of normals, relative to the *mean* irradiance. It
//!   replaces the older nrmse, √(Σ Δω (a − r)²) / √(Σ Δω r²), whose
//!   denominator, the RMS of the reference, a sun inflates: on `sunrise` the
//!   RMS is about 1.4× the mean, so the older figure read 0.94% where the
//!   viewer sees 1.31%.
//! - **worst** = max_n max_c |a_c − r_c| / max(r_c, [`FLOOR`] · Ē_c): the
//!   worst direction relative to its own irradiance, floored at 10% of the
//!   mean so that a nearly black side of a scene does not make every
//!   absolute error look infinite. This is what a viewer sees on the one
//!   side of an object that the RMS averages away (the side a low sun
//!   grazes).
//!
//! A non-finite approximate value makes both figures +∞ (never within a
//! budget). A black reference gives 0 for a black approximation and +∞
//! otherwise.

use glam::DVec3;

use crate::envmap::LatLongMap;

/// The floor of the worst-direction figure, a fraction of the mean.
pub const FLOOR: f64 = 0.1;
/// The grid of normals the figures are measured on.
pub const GRID: (u32, u32) = (64, 32);
/// Default target of the mean-relative RMS.
pub const DEFAULT_RMS: f64 = 0.01;
/// Default target of the worst direction.
pub const DEFAULT_WORST: f64 = 0.05;

/// The two error figures of a diffuse map (module docs).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Figures {
    /// RMS error over the sphere of normals relative to the mean irradiance.
    pub rms_over_mean: f64,
    /// Worst direction relative to its own irradiance, floored at
    /// [`FLOOR`] × the mean.
    pub worst: f64,
    /// The normal of the worst direction (world frame, unit).
    pub worst_normal: [f64; 3],
}

impl Figures {
    /// Both figures infinite: a candidate that cannot be measured.
    pub const FAILED: Figures = Figures {
        rms_over_mean: f64::INFINITY,
        worst: f64::INFINITY,
        worst_normal: [0.0, 1.0, 0.0],
    };

    /// The larger of the two figures, each over its target (≤ 1: both met).
    pub fn over(&self, t: &Targets) -> f64 {
        let r = self.rms_over_mean / t.rms;
        let w = self.worst / t.worst;
        if r.is_nan() || w.is_nan() {
            f64::INFINITY
        } else {
            r.max(w)
        }
    }
}

/// The two targets: the budget the chooser must meet.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Targets {
    /// Target of [`Figures::rms_over_mean`] (default 1%).
    pub rms: f64,
    /// Target of [`Figures::worst`] (default 5%).
    pub worst: f64,
}

impl Default for Targets {
    fn default() -> Self {
        Targets {
            rms: DEFAULT_RMS,
            worst: DEFAULT_WORST,
        }
    }
}

impl Targets {
    /// Whether `f` meets both targets.
    pub fn met(&self, f: &Figures) -> bool {
        f.rms_over_mean <= self.rms && f.worst <= self.worst
    }

    /// Checks the targets are finite and > 0 (a message naming the fix).
    pub fn problem(&self) -> Option<String> {
        let ok = |x: f64| x.is_finite() && x > 0.0;
        (!ok(self.rms) || !ok(self.worst)).then(|| {
            format!(
                "error targets must be finite and > 0 (got rms {} and worst {}); e.g. --budget 0.01 --budget-worst 0.05",
                self.rms, self.worst
            )
        })
    }
}

/// `map` read bilinearly (as a renderer reads it) at the texel centres of a
/// `w × h` lat-long grid of normals.
pub fn at_normals(map: &LatLongMap, w: u32, h: u32) -> LatLongMap {
    LatLongMap::from_texels(w, h, |t| map.sample(t.dir))
}

/// The figures of `approx` against `reference`, both E/π (or both E) on the
/// same grid of normals (module docs). Maps of different sizes give
/// [`Figures::FAILED`].
pub fn figures(approx: &LatLongMap, reference: &LatLongMap) -> Figures {
    if approx.width != reference.width
        || approx.height != reference.height
        || approx.pixels.len() != reference.pixels.len()
    {
        return Figures::FAILED;
    }
    let texels = reference.texels();
    let (mut sum_w, mut mean) = (0.0, [0.0f64; 3]);
    texels.for_each(|t| {
        sum_w += t.solid_angle;
        for (m, r) in mean.iter_mut().zip(t.value) {
            *m += t.solid_angle * r as f64;
        }
    });
    let mean = mean.map(|m| m / sum_w.max(1e-300));
    let grand = mean.iter().sum::<f64>() / 3.0;
    let (mut sq, mut worst, mut worst_normal) = (0.0, 0.0f64, DVec3::Y);
    let mut finite = true;
    texels.for_each(|t| {
        let a = approx.pixels[t.k];
        for c in 0..3 {
            let (a, r) = (a[c] as f64, t.value[c] as f64);
            if !a.is_finite() {
                finite = false;
                continue;
            }
            let d = (a - r).abs();
            sq += t.solid_angle * d * d;
            let floor = (FLOOR * mean[c]).max(r);
            let rel = if floor > 0.0 {
                d / floor
            } else if d == 0.0 {
                0.0
            } else {
                f64::INFINITY
            };
            if rel > worst {
                (worst, worst_normal) = (rel, t.dir);
            }
        }
    });
    if !finite {
        return Figures::FAILED;
    }
    let rms = (sq / (3.0 * sum_w.max(1e-300))).sqrt();
    let rms_over_mean = if grand > 0.0 {
        rms / grand
    } else if rms == 0.0 {
        0.0
    } else {
        f64::INFINITY
    };
    Figures {
        rms_over_mean,
        worst,
        worst_normal: worst_normal.to_array(),
    }
}

#[cfg(test)]
mod tests;
