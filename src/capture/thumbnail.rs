//! `env.png`: the unwrapped probe at a glance, for the operator's check —
//! the world-frame lat-long environment, scaled down, tone-mapped, with the
//! dominant lights (`lights.json`) ringed.
//!
//! Tone mapping: Reinhard et al. 2002's global operator (*Photographic tone
//! reproduction for digital images*, SIGGRAPH): the luminance is scaled to a
//! key of 0.18 over its log-average, `L' = 0.18·L / exp(mean(ln(δ + L)))`,
//! compressed to `L' / (1 + L')`, colour kept by scaling RGB by the same
//! factor, then sRGB-encoded. The log-average is taken over the solid angle
//! (texels weighted by sin θ), so the poles, stretched in a lat-long map,
//! weigh what they cover.

use std::f64::consts::PI;
use std::path::Path;

use glam::DVec3;

use crate::envmap::{dir_to_latlong_uv, LatLongMap, LUMA_709};
use crate::error::Error;
use crate::illum::lights::Light;
use crate::units::srgb_encode;

/// Width of `env.png` (its height is half).
pub const WIDTH: u32 = 512;

/// The ring's colour: magenta, which no sky or interior has.
const RING: [u8; 3] = [255, 0, 255];

/// Luminance ([`LUMA_709`]) of a texel, its non-finite and negative
/// channels as 0.
fn luminance(p: [f32; 3]) -> f64 {
    let c = p.map(|v| if v.is_finite() { v.max(0.0) as f64 } else { 0.0 });
    (0..3).map(|i| LUMA_709[i] * c[i]).sum()
}

/// The map box-filtered to `w × w/2` (a lat-long map is twice as wide as
/// tall; `w` at most the map's width).
fn scaled(map: &LatLongMap, w: u32) -> (u32, u32, Vec<[f64; 3]>) {
    let w = w.clamp(2, map.width.max(2));
    let h = (w / 2).max(1);
    let mut out = vec![[0.0f64; 3]; (w * h) as usize];
    let mut n = vec![0u32; (w * h) as usize];
    for y in 0..map.height {
        for x in 0..map.width {
            let p = map.pixels[(y * map.width + x) as usize];
            let (i, j) = (x * w / map.width, y * h / map.height);
            let k = (j * w + i) as usize;
            for c in 0..3 {
                out[k][c] += if p[c].is_finite() { p[c].max(0.0) as f64 } else { 0.0 };
            }
            n[k] += 1;
        }
    }
    for (o, n) in out.iter_mut().zip(n) {
        *o = o.map(|v| v / n.max(1) as f64);
    }
    (w, h, out)
}

/// The tone-mapped 8-bit RGB of a scaled map (the module's operator).
fn tone_map(w: u32, h: u32, px: &[[f64; 3]]) -> Vec<u8> {
    const DELTA: f64 = 1e-6;
    let (mut sum, mut weight) = (0.0, 0.0);
    for j in 0..h {
        let sin = ((j as f64 + 0.5) / h as f64 * PI).sin();
        for i in 0..w {
            let p = px[(j * w + i) as usize];
            sum += sin * (DELTA + luminance(p.map(|v| v as f32))).ln();
            weight += sin;
        }
    }
    let log_avg = (sum / weight.max(1e-12)).exp();
    let mut out = Vec::with_capacity(px.len() * 3);
    for p in px {
        let l = luminance(p.map(|v| v as f32));
        let scaled = 0.18 * l / log_avg;
        let f = if l > 0.0 { scaled / (1.0 + scaled) / l } else { 0.0 };
        out.extend(p.map(|c| (srgb_encode(c * f) * 255.0).round() as u8));
    }
    out
}

/// Draws a ring of radius `r` px (2 px thick) round (cx, cy), wrapping
/// across the map's left and right edges.
fn ring(rgb: &mut [u8], w: u32, h: u32, cx: f64, cy: f64, r: f64) {
    let reach = (r + 2.0).ceil() as i64;
    for dy in -reach..=reach {
        for dx in -reach..=reach {
            let d = ((dx * dx + dy * dy) as f64).sqrt();
            if (d - r).abs() > 1.0 {
                continue;
            }
            let y = cy.round() as i64 + dy;
            if !(0..h as i64).contains(&y) {
                continue;
            }
            let x = (cx.round() as i64 + dx).rem_euclid(w as i64);
            let k = ((y * w as i64 + x) * 3) as usize;
            rgb[k..k + 3].copy_from_slice(&RING);
        }
    }
}

/// Where a light is ringed on a `w × h` lat-long picture, and how wide:
/// (x, y, radius px). The ring's radius is the light's angular radius
/// (a cap of solid angle Ω has half-angle acos(1 − Ω/2π)), at least 6 px.
pub fn ring_of(light: &Light, w: u32, h: u32) -> (f64, f64, f64) {
    let (u, v) = dir_to_latlong_uv(DVec3::from_array(light.direction));
    let half = (1.0 - light.solid_angle / (2.0 * PI)).clamp(-1.0, 1.0).acos();
    (u * w as f64 - 0.5, v * h as f64 - 0.5, (half / PI * h as f64).max(6.0))
}

/// The PNG's bytes: the map tone-mapped at [`WIDTH`] with `lights` ringed.
pub fn env_png(map: &LatLongMap, lights: &[Light]) -> Result<Vec<u8>, Error> {
    let (w, h, px) = scaled(map, WIDTH);
    let mut rgb = tone_map(w, h, &px);
    for l in lights {
        let (x, y, r) = ring_of(l, w, h);
        ring(&mut rgb, w, h, x, y, r);
    }
    crate::io::png::encode_8bit(w, h, 3, &rgb)
}

/// Writes `env.png` into `dir`, atomically.
pub fn write_env_png(dir: &Path, map: &LatLongMap, lights: &[Light]) -> Result<(), Error> {
    crate::io::atomic::write_atomic(&dir.join("env.png"), &env_png(map, lights)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(w: u32, f: impl Fn(u32, u32) -> [f32; 3]) -> LatLongMap {
        let h = w / 2;
        let pixels = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| f(x, y))
            .collect();
        LatLongMap::new(w, h, pixels)
    }

    #[test]
    fn a_uniform_map_lands_on_the_key() {
        // L' = 0.18 everywhere: displayed 0.18/1.18, sRGB-encoded.
        let png = env_png(&map(1024, |_, _| [3.0, 3.0, 3.0]), &[]).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!((img.width(), img.height()), (512, 256));
        let want = (srgb_encode(0.18 / 1.18) * 255.0).round() as u8;
        assert!(
            img.pixels().all(|p| p.0 == [want; 3]),
            "want {want}, got {:?}",
            img.get_pixel(7, 7)
        );
    }

    #[test]
    fn a_light_is_ringed_where_its_direction_maps() {
        // The sun straight overhead-ish at azimuth 90°: direction (1, 1, 0)/√2.
        let d = DVec3::new(1.0, 1.0, 0.0).normalize();
        let light = Light {
            direction: d.to_array(),
            irradiance: [1.0; 3],
            solid_angle: 1e-3,
        };
        let m = map(1024, |_, _| [0.5, 0.5, 0.5]);
        let img = image::load_from_memory(&env_png(&m, &[light]).unwrap())
            .unwrap()
            .to_rgb8();
        let (x, y, r) = ring_of(&light, 512, 256);
        // u = atan2(1, 0)/2π + 0.5 = 0.75, v = acos(1/√2)/π = 0.25.
        assert!((x - 383.5).abs() < 1e-9 && (y - 63.5).abs() < 1e-9, "({x}, {y})");
        assert_eq!(r, 6.0, "a small light gets the smallest ring");
        let on_ring = img.get_pixel((x + r).round() as u32, y.round() as u32).0;
        assert_eq!(on_ring, RING);
        let centre = img.get_pixel(x.round() as u32, y.round() as u32).0;
        assert_ne!(centre, RING, "the light itself stays visible");
        let magenta = img.pixels().filter(|p| p.0 == RING).count();
        assert!(magenta > 20 && magenta < 200, "{magenta} ring pixels");
    }
}
