//! Debevec–Malik recovery on synthetic, noise-free stacks.

use super::*;
use crate::image::RgbImage;

/// Noise-free frames of a smooth radiance ramp through y = x^(1/2.2).
fn synthetic(times: &[f64], bits: u8) -> (Vec<RgbImage>, Vec<f64>) {
    let (w, h) = (200u32, 100u32);
    let max = ((1u32 << bits) - 1) as f64;
    let images = times
        .iter()
        .map(|t| {
            let pixels = (0..w * h)
                .flat_map(|p| {
                    // Radiance spans 4 decades across the image.
                    let l = 10f64.powf(-3.0 + 4.0 * (p % w) as f64 / w as f64 + 0.01 * (p / w) as f64 / h as f64);
                    let x = (l * t).min(1.0);
                    let z = (x.powf(1.0 / 2.2) * max).round() as u16;
                    [z, z, z]
                })
                .collect();
            RgbImage {
                width: w,
                height: h,
                bit_depth: bits,
                pixels,
            }
        })
        .collect();
    (images, times.to_vec())
}

#[test]
fn recovers_a_known_curve_from_noise_free_data() {
    let (images, t) = synthetic(&[0.01, 0.04, 0.16, 0.64, 2.56], 8);
    let s = Samples::select(&images, &t, 2000);
    let (r, rep) = recover(&s, Weighting::Hat, Lambda::Fixed(DEFAULT_LAMBDA)).unwrap();
    // One global scale (the curve's gauge is arbitrary), then within 2%.
    let codes = 20..=250usize;
    let logs: Vec<f64> = codes
        .clone()
        .map(|z| r.log_exposure[1][z] - 2.2 * (z as f64 / 255.0).ln())
        .collect();
    let offset = logs.iter().sum::<f64>() / logs.len() as f64;
    for (z, d) in codes.zip(&logs) {
        assert!((d - offset).abs() < 0.02, "z={z}: ln error {:.4} ({rep:?})", d - offset);
    }
}
