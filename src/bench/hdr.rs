//! `lightprobe bench hdr`: the HDR stage's speed-against-accuracy trade, on
//! the simulator's paper bracket (640×480), measured against its truth:
//! - response samples against curve error and recovery time;
//! - stops used against the merged map's SNR and error;
//! - hat against noise-optimal weights;
//! - smoothness λ (and `auto`) against curve error, the merge's error over
//!   the noise-model floor, and recovery time.
//!
//! Curve error: the largest and the mean |exp(g − g_true − c) − 1| over codes
//! 20–245 that the samples hit at least 20 times, c the mean log offset (the
//! curve's gauge is arbitrary). Radiance error: median relative error over
//! unflagged, fully covered ball pixels after one scale per channel. SNR: the
//! median of L/σ from the map's own variance channel over the same pixels.

use std::path::Path;
use std::time::Instant;

use crate::camera::sim::SimTruth;
use crate::capture::{open_camera, run_capture, CaptureOptions};
use crate::config::Config;
use crate::error::Error;
use crate::hdr::debevec::{self, Lambda, Weighting};
use crate::hdr::merge::{merge_stack, MergeOptions, MergeWeighting};
use crate::hdr::samples::Samples;
use crate::hdr::stack::ExposureStack;
use crate::hdr::Response;
use crate::image::RadianceMap;
use crate::plot::{palette, Plot, Scale, Series};

/// The measured trade.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct HdrBench {
    /// (samples, max curve error, mean curve error, recovery ms).
    pub samples: Vec<(usize, f64, f64, f64)>,
    /// (stops, frames, median SNR, median radiance error).
    pub stops: Vec<(usize, usize, f64, f64)>,
    /// (weights, median error, p95 error, merge ms).
    pub weights: Vec<(String, f64, f64, f64)>,
    /// Per weighting: (radiance at the half-decade's centre, median error) —
    /// where in the range the two weightings differ.
    pub weights_by_radiance: Vec<(String, Vec<(f64, f64)>)>,
    /// (λ asked, λ chosen per channel, max curve error, merge error over the
    /// noise-model floor: median and p95, recovery ms), at 2000 samples.
    pub lambdas: Vec<(String, [f64; 3], f64, f64, f64, f64)>,
}

fn curve_error(r: &Response, truth: &SimTruth, s: &Samples) -> (f64, f64) {
    let (mut worst, mut sum, mut n) = (0.0f64, 0.0, 0usize);
    for c in 0..3 {
        let counts = s.code_counts(c);
        let d: Vec<f64> = (20..=245usize)
            .filter(|&z| counts[z] >= 20)
            .map(|z| r.log_exposure[c][z] - truth.sensor.response.inverse(z as f64 / 255.0).ln())
            .collect();
        let off = d.iter().sum::<f64>() / d.len().max(1) as f64;
        for v in &d {
            let e = ((v - off).exp() - 1.0).abs();
            worst = worst.max(e);
            sum += e;
            n += 1;
        }
    }
    (worst, sum / n.max(1) as f64)
}

/// One evaluated pixel-channel of a map against the simulator's truth.
#[derive(Clone, Copy, Debug)]
pub struct Scored {
    /// Pixel index.
    pub pixel: usize,
    /// Channel.
    pub channel: usize,
    /// True radiance.
    pub truth: f64,
    /// The channel's scale (the median map/truth ratio).
    pub scale: f64,
    /// |map / scale / truth − 1|.
    pub rel_error: f64,
}

/// The pixel-channels every HDR accuracy figure is taken over: fully
/// covered by the ball, not flagged (clipped or dark in every frame), true
/// radiance > 0; after one global scale per channel, the median map/truth
/// ratio (the curve's gauge is arbitrary). Channel by channel, pixels in order.
pub fn scored_pixels(map: &RadianceMap, truth: &SimTruth) -> Vec<Scored> {
    let rad = &truth.radiance;
    let mut out = Vec::new();
    for c in 0..3 {
        let l = |i: usize| rad.pixels[i][c] as f64;
        let idx: Vec<usize> = (0..map.pixels.len())
            .filter(|&i| rad.ball_coverage[i] == 1.0 && map.flags[i] == 0 && l(i) > 0.0)
            .collect();
        let scale = quantile(idx.iter().map(|&i| map.pixels[i][c] as f64 / l(i)).collect(), 0.5);
        out.extend(idx.iter().map(|&i| Scored {
            pixel: i,
            channel: c,
            truth: l(i),
            scale,
            rel_error: (map.pixels[i][c] as f64 / scale / l(i) - 1.0).abs(),
        }));
    }
    out
}

/// The q-quantile (nearest rank below) of `v`; NaN if empty.
pub fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q) as usize]
}

/// A floor of [`crate::camera::sim::sensor::SensorParams`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Floor {
    /// `photon_noise_floor`: the Cramér–Rao bound of the photo-electrons.
    Photon,
    /// `noise_model_floor`: the best linear unbiased merge of the codes.
    NoiseModel,
}

/// A map's error over a floor: each [`scored_pixels`] relative error divided by
/// its floor σ at the true radiance, as (median, p95) scaled so that 1 means
/// the floor is reached: an estimator at the floor has err/σ = |N(0, 1)|,
/// median 0.6745 and 95th percentile 1.960. `frames`: each frame's
/// (exposure s, ND transmission, gain) as the simulator applied them.
pub fn error_over_floor(map: &RadianceMap, truth: &SimTruth, frames: &[(f64, f64, f64)], floor: Floor) -> (f64, f64) {
    let r: Vec<f64> = scored_pixels(map, truth)
        .iter()
        .filter_map(|p| {
            let sigma = match floor {
                Floor::Photon => truth.sensor.photon_noise_floor(p.truth, p.channel, frames),
                Floor::NoiseModel => truth.sensor.noise_model_floor(p.truth, p.channel, frames),
            };
            sigma.map(|s| p.rel_error / s)
        })
        .collect();
    over_half_normal(r)
}

/// (median, p95) of ratios `r` over |N(0, 1)|'s (0.6745, 1.960): 1 where
/// each ratio is an error over its true σ.
pub fn over_half_normal(r: Vec<f64>) -> (f64, f64) {
    (quantile(r.clone(), 0.5) / 0.6745, quantile(r, 0.95) / 1.960)
}

/// (median error, p95 error, median SNR) of a map against the truth.
fn map_quality(map: &RadianceMap, truth: &SimTruth) -> (f64, f64, f64) {
    let scored = scored_pixels(map, truth);
    let errs: Vec<f64> = scored.iter().map(|p| p.rel_error).collect();
    let snr: Vec<f64> = scored
        .iter()
        .map(|p| map.pixels[p.pixel][p.channel] as f64 / (map.variance[p.pixel][p.channel] as f64).sqrt().max(1e-30))
        .collect();
    (quantile(errs.clone(), 0.5), quantile(errs, 0.95), quantile(snr, 0.5))
}

/// Median relative error ([`scored_pixels`]) in half-decade bins of true radiance with at least 50 pixel-channels.
fn error_by_radiance(map: &RadianceMap, truth: &SimTruth) -> Vec<(f64, f64)> {
    let mut bins: std::collections::BTreeMap<i64, Vec<f64>> = Default::default();
    for p in scored_pixels(map, truth) {
        bins.entry((2.0 * p.truth.log10()).floor() as i64)
            .or_default()
            .push(p.rel_error);
    }
    bins.into_iter()
        .filter(|(_, v)| v.len() >= 50)
        .map(|(b, v)| (10f64.powf((b as f64 + 0.5) / 2.0), quantile(v, 0.5)))
        .collect()
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Runs the benchmark; writes `hdr_samples.png`, `hdr_stops.png`,
/// `hdr_weights.png` and `hdr_lambda.png` into `plots`.
pub fn run(plots: &Path) -> Result<HdrBench, Error> {
    // Removed on return, on error paths too.
    let work = crate::io::atomic::ScratchDir::create(
        std::env::temp_dir().join(format!("lightprobe-bench-hdr-{}", std::process::id())),
    )?;
    let mut cfg = Config::default();
    (cfg.sim.width, cfg.sim.height, cfg.sim.lens.fx, cfg.sim.lens.fy) = (640, 480, 550.0, 550.0);
    let opened = open_camera(&cfg)?;
    let truth = opened.truth.clone().ok_or_else(|| Error::NotSupported {
        what: "the HDR benchmark on this camera".into(),
        fix: "it needs the simulated camera (camera.backend = \"sim\")".into(),
    })?;
    let cap = run_capture(
        &cfg,
        opened,
        work.path(),
        CaptureOptions {
            auto: false,
            cancel: None,
            progress: &mut |_| {},
            label: None,
            position_m: None,
        },
    )?;
    let stack = ExposureStack::from_manifest(&cap.manifest, &cap.dir);
    let images = stack.load_all()?;
    let eff: Vec<f64> = stack.frames.iter().map(|f| f.effective_s()).collect();
    let noise = Weighting::Noise {
        full_well_e: 11_760.0,
        read_noise_e: 4.0,
    };
    let mut out = HdrBench::default();
    let mut best: Option<Response> = None;
    for n in [250usize, 500, 1000, 2000, 4000, 8000, 16000] {
        let mut times = Vec::new();
        let mut result = None;
        for _ in 0..3 {
            let t = Instant::now();
            let s = Samples::select(&images, &eff, n);
            let r = debevec::recover(&s, noise, Lambda::Fixed(debevec::DEFAULT_LAMBDA));
            times.push(ms(t));
            result = r.map(|(r, _)| (r, s));
        }
        let (r, s) = result.ok_or_else(|| Error::invalid("the benchmark's stack", "response recovery failed"))?;
        let (worst, mean) = curve_error(&r, &truth, &s);
        out.samples.push((n, worst, mean, quantile(times, 0.5)));
        if n == 4000 {
            best = Some(r);
        }
    }
    let r = best.ok_or_else(|| Error::invalid("the benchmark's stack", "no curve"))?;
    // Subsets of the paper's stops, by stop index.
    for stops in [
        vec![2usize],
        vec![0, 2],
        vec![0, 2, 3],
        vec![0, 1, 2, 3],
        vec![0, 1, 2, 3, 4],
        vec![0, 1, 2, 3, 4, 5],
    ] {
        let frames: Vec<_> = cap
            .manifest
            .frames
            .iter()
            .zip(&stack.frames)
            .filter(|(m, _)| stops.contains(&m.stop))
            .map(|(_, f)| f.clone())
            .collect();
        let sub = ExposureStack {
            frames,
            camera_id: stack.camera_id.clone(),
        };
        let map = merge_stack(&sub, &r, &MergeOptions::default())?;
        let (med, _, snr) = map_quality(&map, &truth);
        out.stops.push((stops.len(), sub.frames.len(), snr, med));
    }
    for (name, w) in [
        ("noise-optimal", MergeWeighting::default()),
        ("hat (Debevec)", MergeWeighting::Hat),
    ] {
        let t = Instant::now();
        let map = merge_stack(
            &stack,
            &r,
            &MergeOptions {
                weighting: w,
                ..MergeOptions::default()
            },
        )?;
        let elapsed = ms(t);
        let (med, p95, _) = map_quality(&map, &truth);
        out.weights.push((name.into(), med, p95, elapsed));
        out.weights_by_radiance
            .push((name.into(), error_by_radiance(&map, &truth)));
    }
    let frames: Vec<(f64, f64, f64)> = cap
        .manifest
        .frames
        .iter()
        .map(|f| {
            let t = truth
                .frame(f.seq)
                .ok_or_else(|| Error::invalid("the benchmark's stack", "a frame without truth"))?;
            Ok((t.exposure.as_secs_f64(), t.transmission, t.gain))
        })
        .collect::<Result<_, Error>>()?;
    let s = Samples::select(&images, &eff, 2000);
    for (name, lambda) in [
        ("32", Lambda::Fixed(32.0)),
        ("320", Lambda::Fixed(320.0)),
        ("1000 (default)", Lambda::Fixed(debevec::DEFAULT_LAMBDA)),
        ("3200", Lambda::Fixed(3200.0)),
        ("10000", Lambda::Fixed(1e4)),
        ("auto", Lambda::Auto),
    ] {
        let t = Instant::now();
        let (r, report) = debevec::recover(&s, noise, lambda)
            .ok_or_else(|| Error::invalid("the benchmark's stack", "response recovery failed"))?;
        let elapsed = ms(t);
        let map = merge_stack(&stack, &r, &MergeOptions::default())?;
        let (median, p95) = error_over_floor(&map, &truth, &frames, Floor::NoiseModel);
        let (worst, _) = curve_error(&r, &truth, &s);
        out.lambdas
            .push((name.into(), report.lambda, worst, median, p95, elapsed));
    }
    std::fs::create_dir_all(plots).map_err(|e| Error::io("cannot create", plots, e))?;
    plot(&out, plots)?;
    Ok(out)
}

fn plot(b: &HdrBench, dir: &Path) -> Result<(), Error> {
    Plot {
        title: "Response recovery: samples against curve error and time".into(),
        x_label: "samples".into(),
        y_label: "max / mean curve error (fraction); time (s)".into(),
        x_scale: Scale::Log10,
        y_scale: Scale::Log10,
        series: vec![
            Series::new(
                "max error",
                b.samples.iter().map(|s| (s.0 as f64, s.1)).collect(),
                palette(0),
            ),
            Series::new(
                "mean error",
                b.samples.iter().map(|s| (s.0 as f64, s.2)).collect(),
                palette(1),
            ),
            Series::new(
                "time, s",
                b.samples.iter().map(|s| (s.0 as f64, s.3 / 1e3)).collect(),
                palette(2),
            ),
        ],
        ..Plot::default()
    }
    .write_png(&dir.join("hdr_samples.png"))?;
    Plot {
        title: "Merge: stops against SNR".into(),
        x_label: "stops".into(),
        y_label: "median SNR (L/σ) over the ball".into(),
        x_scale: Scale::Linear,
        y_scale: Scale::Log10,
        series: vec![Series::new(
            "SNR",
            b.stops.iter().map(|s| (s.0 as f64, s.2)).collect(),
            palette(0),
        )],
        ..Plot::default()
    }
    .write_png(&dir.join("hdr_stops.png"))?;
    Plot {
        title: "Merge weights: median error against radiance".into(),
        x_label: "true radiance (scene units)".into(),
        y_label: "median relative error".into(),
        x_scale: Scale::Log10,
        y_scale: Scale::Log10,
        series: b
            .weights_by_radiance
            .iter()
            .enumerate()
            .map(|(k, (name, pts))| Series::new(name, pts.clone(), palette(k)))
            .collect(),
        ..Plot::default()
    }
    .write_png(&dir.join("hdr_weights.png"))?;
    let fixed: Vec<_> = b.lambdas.iter().filter(|l| l.0 != "auto").collect();
    Plot {
        title: "Response smoothness: λ against curve error and the merge's error over its floor".into(),
        x_label: "λ".into(),
        y_label: "max curve error (fraction); merge error / floor − 1".into(),
        x_scale: Scale::Log10,
        y_scale: Scale::Log10,
        series: vec![
            Series::new(
                "max curve error",
                fixed.iter().map(|l| (l.1[0], l.2)).collect(),
                palette(0),
            ),
            Series::new(
                "merge / floor − 1, median",
                fixed.iter().map(|l| (l.1[0], (l.3 - 1.0).max(1e-4))).collect(),
                palette(1),
            ),
        ],
        ..Plot::default()
    }
    .write_png(&dir.join("hdr_lambda.png"))
}

/// Formats the four tables.
pub fn table(b: &HdrBench) -> String {
    let mut s = String::from("samples | max curve error | mean curve error | recovery ms\n---|---|---|---\n");
    for r in &b.samples {
        s += &format!("{} | {:.4} | {:.4} | {:.1}\n", r.0, r.1, r.2, r.3);
    }
    s += "\nstops | frames | median SNR | median radiance error\n---|---|---|---\n";
    for r in &b.stops {
        s += &format!("{} | {} | {:.0} | {:.4}\n", r.0, r.1, r.2, r.3);
    }
    s += "\nweights | median error | p95 error | merge ms (21 frames, 640×480)\n---|---|---|---\n";
    for r in &b.weights {
        s += &format!("{} | {:.4} | {:.4} | {:.0}\n", r.0, r.1, r.2, r.3);
    }
    if let [(a, pa), (b_, pb)] = b.weights_by_radiance.as_slice() {
        s += &format!("\nradiance | {a} median error | {b_} median error\n---|---|---\n");
        for ((l, ea), (_, eb)) in pa.iter().zip(pb) {
            s += &format!("{l:.3} | {ea:.4} | {eb:.4}\n");
        }
    }
    s += "\nλ (2000 samples) | chosen (R/G/B) | max curve error | merge / noise floor, median | p95 | recovery ms\n\
          ---|---|---|---|---|---\n";
    for r in &b.lambdas {
        s += &format!(
            "{} | {}/{}/{} | {:.4} | {:.3} | {:.3} | {:.0}\n",
            r.0, r.1[0], r.1[1], r.1[2], r.2, r.3, r.4, r.5
        );
    }
    s
}
