//! Environment radiance: lat-long maps and the simulator's procedural sky.
//!
//! Lat-long convention (DESIGN.md): direction (x, y, z) ↦
//! u = atan2(x, −z)/(2π) + 0.5, v = acos(y)/π; so −Z is the map's centre,
//! +Y (up) is the top row, and u grows towards +X. Texel (i, j) of a W×H map
//! has its centre at ((i + 0.5)/W, (j + 0.5)/H).
//!
//! Every kernel that visits a map's texels does so through one walk,
//! [`Texels`] (`walk`): each texel's (i, j), centre direction, exact solid
//! angle and value, serially or in parallel over rows in a fixed order.

use std::f64::consts::{PI, TAU};

use glam::DVec3;

use crate::image::Image;

mod walk;
pub use walk::{Row, Texel, Texels};

/// Rec. 709 luminance weights, Y = 0.2126 R + 0.7152 G + 0.0722 B (ITU-R
/// BT.709): the one definition of "brightness" of camera-RGB radiance.
pub const LUMA_709: [f64; 3] = [0.2126, 0.7152, 0.0722];

/// Luminance of an RGB radiance ([`LUMA_709`]).
pub fn luminance(p: [f32; 3]) -> f64 {
    LUMA_709[0] * p[0] as f64 + LUMA_709[1] * p[1] as f64 + LUMA_709[2] * p[2] as f64
}

/// Lat-long (u, v) ∈ \[0, 1\]² of a unit direction.
pub fn dir_to_latlong_uv(d: DVec3) -> (f64, f64) {
    let u = d.x.atan2(-d.z) / TAU + 0.5;
    let v = d.y.clamp(-1.0, 1.0).acos() / PI;
    (u, v)
}

/// The unit direction at lat-long (u, v).
pub fn latlong_uv_to_dir(u: f64, v: f64) -> DVec3 {
    dir_from_sin_cos(azimuth_sin_cos(u), polar_sin_cos(v))
}

/// (sin φ, cos φ) of the column coordinate u, φ = 2π(u − ½) = atan2(x, −z).
#[inline]
fn azimuth_sin_cos(u: f64) -> (f64, f64) {
    let phi = (u - 0.5) * TAU;
    (phi.sin(), phi.cos())
}

/// The polar angle θ = πv = acos(y) of the row coordinate v.
#[inline]
fn polar_angle(v: f64) -> f64 {
    v * PI
}

/// (sin θ, cos θ) of the row coordinate v ([`polar_angle`]).
#[inline]
fn polar_sin_cos(v: f64) -> (f64, f64) {
    let theta = polar_angle(v);
    (theta.sin(), theta.cos())
}

/// The direction from its azimuth's and polar angle's sines and cosines:
/// (sin θ sin φ, cos θ, −sin θ cos φ). The one place the product is formed,
/// so a walk with tabulated factors gives [`latlong_uv_to_dir`] bit for bit.
#[inline]
fn dir_from_sin_cos((sin_phi, cos_phi): (f64, f64), (sin_theta, cos_theta): (f64, f64)) -> DVec3 {
    DVec3::new(sin_theta * sin_phi, cos_theta, -sin_theta * cos_phi)
}

/// Normalised texture coordinates of texel (i, j)'s centre in a W×H map.
pub fn texel_center_uv(i: u32, j: u32, width: u32, height: u32) -> (f64, f64) {
    ((i as f64 + 0.5) / width as f64, (j as f64 + 0.5) / height as f64)
}

/// A lat-long RGB radiance map: an [`Image`] of linear RGB read as
/// equirectangular, row-major from the top (v = 0, +Y). It dereferences to
/// its image, so `map.width`, `map.pixels` and the image's methods apply;
/// functions that take any RGB image (the writers) take `&Image<[f32; 3]>`.
#[derive(Clone, Debug, PartialEq)]
pub struct LatLongMap(pub Image<[f32; 3]>);

impl std::ops::Deref for LatLongMap {
    type Target = Image<[f32; 3]>;
    fn deref(&self) -> &Image<[f32; 3]> {
        &self.0
    }
}

impl std::ops::DerefMut for LatLongMap {
    fn deref_mut(&mut self) -> &mut Image<[f32; 3]> {
        &mut self.0
    }
}

impl From<Image<[f32; 3]>> for LatLongMap {
    fn from(image: Image<[f32; 3]>) -> Self {
        LatLongMap(image)
    }
}

impl LatLongMap {
    /// A map of `width × height` texels (checked where it is used: the
    /// readers, writers and kernels validate the length against the size).
    pub fn new(width: u32, height: u32, pixels: Vec<[f32; 3]>) -> Self {
        LatLongMap(Image { width, height, pixels })
    }

    /// Solid angle of row `j`'s texels: (2π/W)·(cos θ₀ − cos θ₁).
    pub fn texel_solid_angle(&self, j: u32) -> f64 {
        let t0 = j as f64 / self.height as f64 * PI;
        let t1 = (j + 1) as f64 / self.height as f64 * PI;
        TAU / self.width as f64 * (t0.cos() - t1.cos())
    }

    /// Bilinear lookup; u wraps, v clamps.
    pub fn sample(&self, d: DVec3) -> [f32; 3] {
        let (u, v) = dir_to_latlong_uv(d);
        let (w, h) = (self.width as f64, self.height as f64);
        let x = u * w - 0.5;
        let y = (v * h - 0.5).clamp(0.0, h - 1.0);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
        let wrap = |i: f64| (i.rem_euclid(w)) as usize;
        let (xa, xb) = (wrap(x0), wrap(x0 + 1.0));
        let (ya, yb) = (y0 as usize, (y0 as usize + 1).min(self.height as usize - 1));
        let at = |xx: usize, yy: usize| self.pixels[yy * self.width as usize + xx];
        let mut out = [0.0f32; 3];
        for (c, o) in out.iter_mut().enumerate() {
            let top = at(xa, ya)[c] * (1.0 - fx) + at(xb, ya)[c] * fx;
            let bot = at(xa, yb)[c] * (1.0 - fx) + at(xb, yb)[c] * fx;
            *o = top * (1.0 - fy) + bot * fy;
        }
        out
    }

    /// Largest finite value in the map.
    pub fn peak(&self) -> f32 {
        self.pixels.iter().flat_map(|p| p.iter().copied()).fold(0.0, f32::max)
    }
}

/// A rectangular light source (a window) in azimuth/elevation.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Window {
    /// Azimuth range (radians, atan2(x, −z)).
    pub azimuth: (f64, f64),
    /// Elevation range (radians above the horizon).
    pub elevation: (f64, f64),
    /// RGB radiance (scene units).
    pub radiance: [f32; 3],
}

/// The built-in procedural environment: sky, sun, ground and bright windows
/// of known radiance (scene units). Values are exact ground truth.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ProceduralSky {
    /// Unit direction towards the sun.
    pub sun_direction: [f64; 3],
    /// Angular radius of the sun disc (radians). 1.5°: a hazy sun, wider than
    /// the real 0.27° so the simulator's ball resolves it.
    pub sun_radius: f64,
    /// Sun radiance.
    pub sun_radiance: [f32; 3],
    /// Sky radiance at the zenith.
    pub zenith: [f32; 3],
    /// Sky radiance at the horizon.
    pub horizon: [f32; 3],
    /// Ground radiance (below the horizon).
    pub ground: [f32; 3],
    /// Bright windows.
    pub windows: Vec<Window>,
}

impl Default for ProceduralSky {
    fn default() -> Self {
        let (el, az) = (35f64.to_radians(), 40f64.to_radians());
        ProceduralSky {
            sun_direction: [el.cos() * az.sin(), el.sin(), -el.cos() * az.cos()],
            sun_radius: 1.5f64.to_radians(),
            sun_radiance: [2.0e4, 1.9e4, 1.7e4],
            zenith: [0.25, 0.4, 0.8],
            horizon: [1.0, 1.05, 1.1],
            ground: [0.12, 0.10, 0.08],
            windows: vec![
                Window {
                    azimuth: (-2.2, -1.9),
                    elevation: (0.05, 0.35),
                    radiance: [20.0, 18.0, 14.0],
                },
                Window {
                    azimuth: (2.4, 2.7),
                    elevation: (0.1, 0.3),
                    radiance: [12.0, 12.0, 13.0],
                },
                Window {
                    azimuth: (-0.9, -0.7),
                    elevation: (0.2, 0.5),
                    radiance: [30.0, 31.0, 34.0],
                },
            ],
        }
    }
}

impl ProceduralSky {
    /// Radiance arriving from direction `d` (unit).
    pub fn radiance(&self, d: DVec3) -> [f32; 3] {
        let sun = DVec3::from_array(self.sun_direction);
        if d.dot(sun) >= self.sun_radius.cos() {
            return self.sun_radiance;
        }
        let elevation = d.y.clamp(-1.0, 1.0).asin();
        let azimuth = d.x.atan2(-d.z);
        for w in &self.windows {
            if (w.azimuth.0..=w.azimuth.1).contains(&azimuth) && (w.elevation.0..=w.elevation.1).contains(&elevation) {
                return w.radiance;
            }
        }
        if d.y < 0.0 {
            return self.ground;
        }
        let t = (1.0 - d.y).powi(3) as f32;
        std::array::from_fn(|c| self.zenith[c] + (self.horizon[c] - self.zenith[c]) * t)
    }
}

/// What the simulated ball reflects.
#[derive(Clone, Debug)]
pub enum Environment {
    /// The built-in procedural sky.
    Procedural(ProceduralSky),
    /// A lat-long map (e.g. from `tests/data/valid/envmaps`).
    LatLong(LatLongMap),
}

impl Environment {
    /// Radiance from direction `d` (unit, world frame).
    pub fn radiance(&self, d: DVec3) -> [f32; 3] {
        match self {
            Environment::Procedural(s) => s.radiance(d),
            Environment::LatLong(m) => m.sample(d),
        }
    }

    /// Rasterises the environment into a W×H lat-long map, point-sampled at
    /// texel centres with `ss`×`ss` supersampling.
    pub fn to_latlong(&self, width: u32, height: u32, ss: u32) -> LatLongMap {
        self.to_latlong_in(glam::DMat3::IDENTITY, width, height, ss)
    }

    /// [`Environment::to_latlong`] in another frame: texel direction d of
    /// the map reads the environment at `world_from_map · d`.
    pub fn to_latlong_in(&self, world_from_map: glam::DMat3, width: u32, height: u32, ss: u32) -> LatLongMap {
        let mut data = vec![[0f32; 3]; (width * height) as usize];
        let n = (ss * ss) as f32;
        for j in 0..height {
            for i in 0..width {
                let mut acc = [0f32; 3];
                for sy in 0..ss {
                    for sx in 0..ss {
                        let u = (i as f64 + (sx as f64 + 0.5) / ss as f64) / width as f64;
                        let v = (j as f64 + (sy as f64 + 0.5) / ss as f64) / height as f64;
                        let l = self.radiance(world_from_map * latlong_uv_to_dir(u, v));
                        for c in 0..3 {
                            acc[c] += l[c] / n;
                        }
                    }
                }
                data[(j * width + i) as usize] = acc;
            }
        }
        LatLongMap::new(width, height, data)
    }
}

/// Box-filters by an integer `factor` in both axes, weighting each texel by
/// its solid angle, so the map's Σ L Δω is unchanged.
pub fn downsample(map: &LatLongMap, factor: u32) -> LatLongMap {
    let f = factor.max(1);
    let (w, h) = (map.width / f, map.height / f);
    let mut data = vec![[0f32; 3]; (w * h) as usize];
    for jo in 0..h {
        let mut wsum = 0.0;
        let mut acc = vec![[0f64; 3]; w as usize];
        for dj in 0..f {
            let j = jo * f + dj;
            let dw = map.texel_solid_angle(j);
            wsum += dw * f as f64;
            for io in 0..w {
                for di in 0..f {
                    let p = map.pixels[(j * map.width + io * f + di) as usize];
                    for c in 0..3 {
                        acc[io as usize][c] += p[c] as f64 * dw;
                    }
                }
            }
        }
        for io in 0..w as usize {
            for c in 0..3 {
                data[jo as usize * w as usize + io][c] = (acc[io][c] / wsum) as f32;
            }
        }
    }
    LatLongMap::new(w, h, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latlong_convention_matches_design() {
        // −Z is the centre of the map, +Y the top, +X at u = 0.75.
        let (u, v) = dir_to_latlong_uv(DVec3::new(0.0, 0.0, -1.0));
        assert!((u - 0.5).abs() < 1e-12 && (v - 0.5).abs() < 1e-12);
        let (_, v) = dir_to_latlong_uv(DVec3::Y);
        assert!(v.abs() < 1e-12);
        let (u, _) = dir_to_latlong_uv(DVec3::X);
        assert!((u - 0.75).abs() < 1e-12);
        for &(u, v) in &[(0.1, 0.2), (0.6, 0.9), (0.99, 0.5)] {
            let (u2, v2) = dir_to_latlong_uv(latlong_uv_to_dir(u, v));
            assert!((u - u2).abs() < 1e-12 && (v - v2).abs() < 1e-12);
        }
    }

    #[test]
    fn latlong_solid_angles_sum_to_sphere() {
        let m = LatLongMap::new(64, 32, vec![[1.0; 3]; 64 * 32]);
        let total: f64 = (0..32).map(|j| m.texel_solid_angle(j) * 64.0).sum();
        assert!((total - 4.0 * PI).abs() < 1e-9);
    }

    #[test]
    fn procedural_sky_has_known_sun_and_ground() {
        let s = ProceduralSky::default();
        assert_eq!(s.radiance(DVec3::from_array(s.sun_direction)), s.sun_radiance);
        assert_eq!(s.radiance(DVec3::new(0.0, -1.0, 0.0)), s.ground);
        assert_eq!(s.radiance(DVec3::Y), s.zenith);
    }
}
