//! The image-forming part of the simulator: traced radiance and the sensor,
//! no timing. Shared by the streaming webcam and the simulated DSLR body.

use std::sync::Arc;
use std::time::Duration;

use rayon::prelude::*;

use super::scene::RadianceImage;
use super::sensor::fast::FastSensor;
use super::sensor::{SensorModel, SensorParams};
use crate::geom::CameraModel;
use crate::rng::Rng;

/// Radiance, vignetting and sensor: exposes frames.
#[derive(Clone)]
pub struct SimImager {
    radiance: Arc<RadianceImage>,
    vignette: Option<Arc<Vec<f32>>>,
    sensor: SensorParams,
    /// The fast sampler's tables, when the sensor's model is `fast`.
    fast: Option<Arc<FastSensor>>,
    seed: u64,
}

impl SimImager {
    /// The imager of `radiance` seen by `camera` through `sensor`, its noise
    /// seeded by `seed`.
    pub fn new(radiance: Arc<RadianceImage>, camera: &CameraModel, sensor: &SensorParams, seed: u64) -> Self {
        let vignette = (sensor.vignetting > 0.0).then(|| Arc::new(vignette_map(camera, sensor.vignetting)));
        let fast = (sensor.model == SensorModel::Fast).then(|| Arc::new(FastSensor::new(sensor)));
        SimImager {
            radiance,
            vignette,
            sensor: sensor.clone(),
            fast,
            seed,
        }
    }

    /// Exposes frame `seq` for `exposure` at `gain` through transmission
    /// `transmission`, with flicker factor `flicker`. Rows are drawn in
    /// parallel, row y of frame `seq` from `Rng::stream(seed, seq, y)`.
    pub fn expose(&self, seq: u64, exposure: Duration, gain: f64, transmission: f64, flicker: f64) -> Vec<u16> {
        self.expose_radiance(&self.radiance, seq, exposure, gain, transmission, flicker)
    }

    /// [`SimImager::expose`] of another radiance image of the same size (the
    /// scene with a card held in front of it).
    pub fn expose_radiance(
        &self,
        radiance: &RadianceImage,
        seq: u64,
        exposure: Duration,
        gain: f64,
        transmission: f64,
        flicker: f64,
    ) -> Vec<u16> {
        let (w, h) = (radiance.width as usize, radiance.height as usize);
        let s = &self.sensor;
        let k: [f64; 3] =
            std::array::from_fn(|c| s.mean_electrons(1.0, c, exposure.as_secs_f64(), transmission) * flicker);
        let mut out = vec![0u16; w * h * 3];
        out.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
            let mut rng = Rng::stream(self.seed, seq, y as u64);
            let pixels = &radiance.pixels[y * w..(y + 1) * w];
            let vignette = self.vignette.as_ref().map(|m| &m[y * w..(y + 1) * w]);
            match &self.fast {
                Some(fast) => fast_row(fast, gain, &k, pixels, vignette, row, &mut rng),
                None => {
                    for (x, (codes, l)) in row.chunks_exact_mut(3).zip(pixels).enumerate() {
                        let v = vignette.map_or(1.0, |m| m[x] as f64);
                        for c in 0..3 {
                            codes[c] = s.sample(l[c] as f64 * k[c] * v, gain, &mut rng);
                        }
                    }
                }
            }
        });
        if let Some(tone) = s.exposure_tone_table(exposure.as_secs_f64()) {
            out.par_iter_mut().for_each(|z| *z = tone[*z as usize]);
        }
        out
    }

    /// Width and height.
    pub fn size(&self) -> (u32, u32) {
        (self.radiance.width, self.radiance.height)
    }

    /// Output bit depth.
    pub fn bit_depth(&self) -> u8 {
        self.sensor.output_bits
    }
}

/// One row by the fast sampler: the row's mean electrons (a loop the
/// compiler vectorises), then [`FastSensor::row`].
fn fast_row(
    fast: &FastSensor,
    gain: f64,
    k: &[f64; 3],
    pixels: &[[f32; 3]],
    vignette: Option<&[f32]>,
    row: &mut [u16],
    rng: &mut Rng,
) {
    let mut lambda = vec![0.0f64; row.len()];
    match vignette {
        Some(v) => {
            for ((out, l), v) in lambda.chunks_exact_mut(3).zip(pixels).zip(v) {
                for c in 0..3 {
                    out[c] = l[c] as f64 * k[c] * *v as f64;
                }
            }
        }
        None => {
            for (out, l) in lambda.chunks_exact_mut(3).zip(pixels) {
                for c in 0..3 {
                    out[c] = l[c] as f64 * k[c];
                }
            }
        }
    }
    fast.row(&lambda, gain, rng, row);
}

/// Vignetting v = 1 − s·(1 − cos⁴θ) per pixel, θ the angle off the axis.
fn vignette_map(cam: &CameraModel, strength: f64) -> Vec<f32> {
    let mut v = Vec::with_capacity((cam.width * cam.height) as usize);
    for y in 0..cam.height {
        for x in 0..cam.width {
            let ray = cam.unproject(glam::DVec2::new(x as f64, y as f64));
            v.push((1.0 - strength * (1.0 - ray.z.powi(4))) as f32);
        }
    }
    v
}
