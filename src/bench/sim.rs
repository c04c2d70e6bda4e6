//! `lightprobe bench sim`: what a simulated frame costs, exact sampler
//! against fast, and where the exact sampler's time goes.
//!
//! On the default scene (1280 × 960, the built-in sky, 2 × 2 samples a
//! pixel):
//! - *trace*: `Scene::render` once, and a second camera open (served by the
//!   trace cache);
//! - *frames*: wall time of one `SimImager::expose` per sampler at three
//!   exposures (many pixels dark, mid-range, mostly clipped), on all cores:
//!   the best of the timed frames (the least disturbed by other work on a
//!   shared machine) and their median;
//! - *pieces*: single-threaded nanoseconds per sample of each step of the
//!   exact chain and of the fast one, over the mean electrons of the
//!   mid-range frame, so that the table says which step costs what.

use std::hint::black_box;
use std::time::{Duration, Instant};

use crate::camera::sim::scene::{rig_pose, Scene};
use crate::camera::sim::sensor::fast::FastSensor;
use crate::camera::sim::sensor::{SensorModel, SensorParams};
use crate::camera::sim::{SimCamera, SimImager, SimParams};
use crate::envmap::{Environment, ProceduralSky};
use crate::error::Error;
use crate::rng::{Rng, Ziggurat};

/// The measurements.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SimBench {
    /// Frame size.
    pub width: u32,
    /// Frame size.
    pub height: u32,
    /// Rayon threads.
    pub threads: usize,
    /// One trace, ms.
    pub trace_ms: f64,
    /// A second open of the same camera, ms.
    pub cached_open_ms: f64,
    /// Frame times per exposure.
    pub frames: Vec<FrameTimes>,
    /// (piece, ns per sample).
    pub pieces: Vec<(String, f64)>,
}

/// One exposure's frame times, ms: (best, median) per sampler.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct FrameTimes {
    /// Exposure, seconds.
    pub exposure_s: f64,
    /// The exact sampler: (best, median) ms.
    pub exact_ms: (f64, f64),
    /// The fast sampler: (best, median) ms.
    pub fast_ms: (f64, f64),
}

/// The best and the median of `n` timings of `f`, in ms.
fn best_and_median_ms(n: usize, mut f: impl FnMut()) -> (f64, f64) {
    let t: Vec<f64> = (0..n.max(1))
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let best = t.iter().copied().fold(f64::INFINITY, f64::min);
    (best, crate::stats::median(t).unwrap_or(f64::NAN))
}

/// Nanoseconds per item of `f` over `items`.
fn per_sample_ns<T>(items: &[T], mut f: impl FnMut(&T)) -> f64 {
    let t0 = Instant::now();
    for it in items {
        f(it);
    }
    t0.elapsed().as_secs_f64() * 1e9 / items.len().max(1) as f64
}

/// Runs the benchmark with `frames` timed frames per (exposure, sampler).
pub fn run(frames: usize) -> Result<SimBench, Error> {
    let params = SimParams::default();
    let env = Environment::Procedural(ProceduralSky::default());
    let camera = params.camera_model();
    let pose = rig_pose(
        params.ball.distance_m,
        params.yaw_deg.to_radians(),
        params.pitch_deg.to_radians(),
    );
    let t0 = Instant::now();
    black_box(Scene::of(&camera, pose, &params.ball, &env).render(params.antialias));
    let trace_ms = t0.elapsed().as_secs_f64() * 1e3;
    let first = SimCamera::new(params.clone(), &env)?;
    let t0 = Instant::now();
    black_box(SimCamera::new(params.clone(), &env)?);
    let cached_open_ms = t0.elapsed().as_secs_f64() * 1e3;
    let radiance = first.truth().radiance;
    let sensor = |model| SensorParams {
        model,
        ..params.sensor.clone()
    };
    let exact = SimImager::new(radiance.clone(), &camera, &sensor(SensorModel::Exact), params.seed);
    let fast = SimImager::new(radiance.clone(), &camera, &sensor(SensorModel::Fast), params.seed);
    let mut rows = Vec::new();
    for (i, exposure) in [0.005, 1.0 / 30.0, 0.2047].into_iter().enumerate() {
        let t = Duration::from_secs_f64(exposure);
        let mut seq = 1000 * i as u64;
        let mut time = |imager: &SimImager| {
            best_and_median_ms(frames, || {
                seq += 1;
                black_box(imager.expose(seq, t, 1.0, 1.0, 1.0));
            })
        };
        rows.push(FrameTimes {
            exposure_s: exposure,
            exact_ms: time(&exact),
            fast_ms: time(&fast),
        });
    }
    // The mid-range frame's mean electrons, every pixel and channel.
    let s = sensor(SensorModel::Exact);
    let k: [f64; 3] = std::array::from_fn(|c| s.mean_electrons(1.0, c, 1.0 / 30.0, 1.0));
    let lambdas: Vec<f64> = radiance
        .pixels
        .iter()
        .flat_map(|l| (0..3).map(move |c| l[c] as f64 * k[c]))
        .collect();
    Ok(SimBench {
        width: radiance.width,
        height: radiance.height,
        threads: rayon::current_num_threads(),
        trace_ms,
        cached_open_ms,
        frames: rows,
        pieces: pieces(&s, &lambdas),
    })
}

/// Single-threaded cost of each step, ns per sample.
fn pieces(s: &SensorParams, lambdas: &[f64]) -> Vec<(String, f64)> {
    let mut rng = Rng::new(1);
    let zig = Ziggurat::get();
    let full = s.adc_full_scale_e();
    let adc_max = ((1u32 << s.adc_bits) - 1) as f64;
    let fast = FastSensor::new(s);
    let mut out = Vec::new();
    let mut piece = |name: &str, ns: f64| out.push((name.to_string(), ns));
    piece(
        "64 random bits (xoshiro256++)",
        per_sample_ns(lambdas, |_| {
            black_box(rng.next_u64());
        }),
    );
    piece(
        "exact: Poisson draw (Knuth < 30 e⁻, else a Box–Muller normal)",
        per_sample_ns(lambdas, |&l| {
            black_box(rng.poisson(l));
        }),
    );
    piece(
        "exact: read-noise normal (Box–Muller: ln, sqrt, cos)",
        per_sample_ns(lambdas, |_| {
            black_box(rng.normal());
        }),
    );
    piece(
        "exact: ADC scale, clamp and round",
        per_sample_ns(lambdas, |&l| {
            black_box(((l / full).clamp(0.0, 1.0) * adc_max).round() / adc_max);
        }),
    );
    piece(
        "exact: response curve f (powf) and output round",
        per_sample_ns(lambdas, |&l| {
            black_box((s.response.forward((l / full).clamp(0.0, 1.0)) * 255.0).round() as u16);
        }),
    );
    piece(
        "exact: the whole sample",
        per_sample_ns(lambdas, |&l| {
            black_box(s.sample(l, 1.0, &mut rng));
        }),
    );
    piece(
        "fast: ziggurat normal",
        per_sample_ns(lambdas, |_| {
            black_box(zig.sample(&mut rng));
        }),
    );
    let mut codes = vec![0u16; 3 * 1280];
    piece(
        "fast: the whole sample (in rows)",
        per_sample_ns(&lambdas.chunks(codes.len()).collect::<Vec<_>>(), |row| {
            fast.row(row, 1.0, &mut rng, &mut codes[..row.len()]);
            black_box(&codes);
        }) / codes.len() as f64,
    );
    out
}

/// The Markdown tables.
pub fn table(b: &SimBench) -> String {
    let mut s = format!(
        "{}×{} frame, built-in sky, {} threads.\n\nTrace (2×2 samples a pixel): {:.0} ms; a second open of the same camera: {:.2} ms (the trace cache).\n\n",
        b.width, b.height, b.threads, b.trace_ms, b.cached_open_ms
    );
    s += "exposure s | exact ms/frame best (median) | fast ms/frame best (median) | exact/fast (best)\n";
    s += "---------- | ---------------------------- | --------------------------- | -----------------\n";
    for f in &b.frames {
        let (exact, fast) = (f.exact_ms, f.fast_ms);
        s += &format!(
            "{:>10.4} | {:>14.1} ({:>6.1}) | {:>13.1} ({:>6.1}) | {:>10.1}\n",
            f.exposure_s,
            exact.0,
            exact.1,
            fast.0,
            fast.1,
            exact.0 / fast.0
        );
    }
    s += "\npiece (one thread, the 1/30 s frame's samples) | ns/sample\n";
    s += "----- | ---------\n";
    for (name, ns) in &b.pieces {
        s += &format!("{name} | {ns:.1}\n");
    }
    s
}
