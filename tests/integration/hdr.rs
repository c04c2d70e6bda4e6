//! HDR against the simulator's truth: response recovery and the merge on the
//! paper's six stops with the default sensor profile.

use lightprobe::bench::hdr::{error_over_floor, over_half_normal, quantile, scored_pixels, Floor};
use lightprobe::camera::sim::sensor::SensorParams;
use lightprobe::camera::sim::SimTruth;
use lightprobe::hdr::debevec::{self, Lambda, Weighting};
use lightprobe::hdr::merge::{merge_stack, MergeOptions};
use lightprobe::hdr::samples::Samples;
use lightprobe::hdr::stack::ExposureStack;
use lightprobe::hdr::Response;
use lightprobe::image::{RadianceMap, FLAG_CLIPPED};

/// Captures the paper's stops at 640×480 and returns (stack, truth, folder guard).
pub fn paper_capture() -> (ExposureStack, SimTruth, tempfile::TempDir) {
    paper_capture_seeded(1)
}

/// [`paper_capture`] with the simulator's noise seeded by `seed`.
fn paper_capture_seeded(seed: u64) -> (ExposureStack, SimTruth, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = crate::common::small_config(&format!(
        "[sim]\nseed = {seed}\nwidth = 640\nheight = 480\n[sim.lens]\nfx = 550.0\nfy = 550.0\n"
    ));
    let (s, truth) = crate::common::capture(&cfg, dir.path()).unwrap();
    let stack = ExposureStack::read(&s.dir.join("manifest.json")).unwrap();
    (stack, truth, dir)
}

/// 6000 samples, noise-aware weights for the default sensor, default λ.
fn recover_default(stack: &ExposureStack) -> (Samples, Response, debevec::RecoveryReport) {
    recover_at(stack, Lambda::Fixed(debevec::DEFAULT_LAMBDA))
}

/// [`recover_default`] with smoothness `lambda`.
fn recover_at(stack: &ExposureStack, lambda: Lambda) -> (Samples, Response, debevec::RecoveryReport) {
    let images = stack.load_all().unwrap();
    let eff: Vec<f64> = stack.frames.iter().map(|f| f.effective_s()).collect();
    let samples = Samples::select(&images, &eff, 6000);
    let w = Weighting::Noise {
        full_well_e: 11_760.0,
        read_noise_e: 4.0,
    };
    let (r, report) = debevec::recover(&samples, w, lambda).unwrap();
    (samples, r, report)
}

/// ln of the simulator's true exposure for code z: ln f⁻¹(z / 255).
pub fn true_log_exposure(truth: &SimTruth, z: usize) -> Option<f64> {
    Some(truth.sensor.response.inverse(z as f64 / 255.0).ln())
}

/// Largest relative error of exp(g) against the truth over the codes in
/// lo..=hi that the scene produced at least 20 times in that channel's
/// samples (unobserved codes are extrapolation, not recovery), after one
/// global scale per channel — the curve's gauge is arbitrary — taken as the
/// mean log ratio. Returns (error, fraction of lo..=hi checked).
fn response_error(r: &Response, truth: &SimTruth, samples: &Samples, lo: usize, hi: usize) -> (f64, f64) {
    let mut worst: f64 = 0.0;
    let mut checked = 0;
    for c in 0..3 {
        let counts = samples.code_counts(c);
        let d: Vec<f64> = (lo..=hi)
            .filter(|&z| counts[z] >= 20)
            .filter_map(|z| true_log_exposure(truth, z).map(|t| r.log_exposure[c][z] - t))
            .collect();
        checked += d.len();
        let offset = d.iter().sum::<f64>() / d.len().max(1) as f64;
        worst = d
            .iter()
            .map(|v| (v - offset).exp() - 1.0)
            .map(f64::abs)
            .fold(worst, f64::max);
    }
    (worst, checked as f64 / (3 * (hi - lo + 1)) as f64)
}

#[test]
fn recovered_response_is_within_2_percent_of_the_simulator_over_codes_10_to_245() {
    let (stack, truth, _d) = paper_capture();
    let (samples, r, report) = recover_default(&stack);
    let (err, coverage) = response_error(&r, &truth, &samples, 10, 245);
    assert!(coverage > 0.8, "the scene must exercise most codes: {coverage:.2}");
    assert!(
        err < 0.02,
        "response error {err:.4} over {:.0}% of codes 10–245, report {report:?}",
        coverage * 100.0
    );
    assert!(report.condition.iter().all(|c| c.is_finite() && *c > 1.0), "{report:?}");
    assert!(
        r.log_exposure.iter().all(|g| g.windows(2).all(|w| w[0] <= w[1])),
        "monotone"
    );
    // The solve itself is monotone here (the projection had nothing to do),
    // and its data residual is the sensor noise's size (measured 0.007 ln).
    assert_eq!(report.monotone_fixes, [0; 3], "{report:?}");
    assert!(
        report.residual_rms.iter().all(|v| (0.002..0.02).contains(v)),
        "{report:?}"
    );
    assert_eq!(report.scale_ln, [0.0; 3], "the solve pins g(z_mid) = 0 itself");
}

/// (true radiance, relative error) of unclipped, fully covered ball pixels
/// after one global scale per channel ([`scored_pixels`]).
pub fn radiance_errors(map: &RadianceMap, truth: &SimTruth) -> Vec<(f64, f64)> {
    scored_pixels(map, truth)
        .iter()
        .map(|p| (p.truth, p.rel_error))
        .collect()
}

#[test]
fn merged_radiance_matches_the_truth_median_1_percent_p95_3_percent() {
    let (stack, truth, _d) = paper_capture();
    let (_, r, _) = recover_default(&stack);
    let map = merge_stack(&stack, &r, &MergeOptions::default()).unwrap();
    assert!(map.audit().is_none(), "{:?}", map.audit());
    let errs = radiance_errors(&map, &truth);
    let e: Vec<f64> = errs.iter().map(|p| p.1).collect();
    let (median, p95) = (quantile(e.clone(), 0.5), quantile(e, 0.95));
    let mut decades = String::new();
    for d in -3..6 {
        let (lo, hi) = (10f64.powi(d), 10f64.powi(d + 1));
        let v: Vec<f64> = errs.iter().filter(|p| p.0 >= lo && p.0 < hi).map(|p| p.1).collect();
        if !v.is_empty() {
            decades += &format!(" [{lo:.0e},{hi:.0e}): n={} median {:.4}", v.len(), quantile(v, 0.5));
        }
    }
    eprintln!("radiance error median {median:.4}, p95 {p95:.4};{decades}");
    assert!(
        median <= 0.01 && p95 <= 0.03,
        "median {median:.4} p95 {p95:.4};{decades}"
    );
    // The sun is clipped in every frame: a flagged lower bound, never 0/NaN/inf.
    let clipped: Vec<usize> = (0..map.flags.len())
        .filter(|&i| map.flags[i] & FLAG_CLIPPED != 0)
        .collect();
    assert!(!clipped.is_empty(), "the sun clips at 1/200 s");
    for &i in &clipped {
        assert!(map.pixels[i].iter().all(|v| v.is_finite() && *v > 0.0));
    }
}

/// Each frame's (exposure, transmission, gain), as the capture's
/// `truth.json` records them (its sensor profile checked against the
/// simulator's own).
fn truth_frames(stack: &ExposureStack, truth: &SimTruth) -> Vec<(f64, f64, f64)> {
    let capture_dir = stack.frames[0].path.parent().and_then(|p| p.parent()).unwrap();
    let file: serde_json::Value =
        serde_json::from_slice(&std::fs::read(capture_dir.join("truth.json")).unwrap()).unwrap();
    let sensor: SensorParams = serde_json::from_value(file["sensor"].clone()).unwrap();
    assert_eq!(sensor, truth.sensor, "truth.json holds the simulator's sensor profile");
    let frames: Vec<(f64, f64, f64)> = file["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            assert_eq!(f["recorded"], true);
            assert_eq!(f["flicker"], 1.0, "the floors assume no flicker");
            let g = |k: &str| f[k].as_f64().unwrap();
            (g("exposure_s"), g("transmission"), g("gain"))
        })
        .collect();
    assert_eq!(frames.len(), stack.frames.len(), "one truth record per frame");
    frames
}

/// The merge against the information in the frames: each pixel's error over
/// a floor s, as (median, p95) of err/s scaled so that 1 means the floor is
/// reached. For an estimator that reaches it, err/s is |N(0, 1)| (median
/// 0.674, 95th percentile 1.960). Two floors (`SensorParams`):
/// - the noise-model floor: the best linear unbiased merge of these frames
///   (the true curve, oracle inverse-variance weights from shot, read and
///   quantisation noise);
/// - the photon-noise floor: the Cramér–Rao bound from the photo-electrons
///   alone, 1/√(electrons), lower still.
fn floor_ratios(stack: &ExposureStack, truth: &SimTruth, map: &RadianceMap) -> [(f64, f64); 2] {
    let frames = truth_frames(stack, truth);
    [Floor::NoiseModel, Floor::Photon].map(|f| error_over_floor(map, truth, &frames, f))
}

/// How much of the frames' information the merge, with its *recovered* curve
/// and weights from the observed codes, leaves unused. (With the simulator's
/// true curve the same merge reaches 1.01 of the noise-model floor; the
/// recovered curve's code-to-code error is the rest. At the old default
/// λ = 32 it was 1.14.)
#[test]
fn merge_error_is_within_10_percent_of_the_noise_model_floor() {
    let (stack, truth, _d) = paper_capture();
    let (_, r, _) = recover_default(&stack);
    let map = merge_stack(&stack, &r, &MergeOptions::default()).unwrap();
    let [(median, p95), (pm, pp)] = floor_ratios(&stack, &truth, &map);
    eprintln!(
        "merge error / noise-model floor: median {median:.3}, p95 {p95:.3}; \
         / photon-noise floor: median {pm:.3}, p95 {pp:.3} (1 = reaches it)"
    );
    assert!(median <= 1.1 && p95 <= 1.1, "median {median:.3} p95 {p95:.3}");
    assert!(pm >= median && pp >= p95, "the photon floor is the lower one");
}

/// `--lambda auto`: cross-validation over radiance bands picks a λ whose
/// curve is within 2% over codes 10–245 and whose merge is within 10% of
/// the noise-model floor, like the default's.
///
/// The curve error of one capture is a maximum over ~700 codes of a noisy
/// estimate: over the simulator's seeds 1–42, auto's exceeded 2% in 11 of
/// 84 captures (4 of 42 with the exact sensor sampler, 7 of 42 with the
/// fast one; median 1.5%), so one capture tests its noise draw rather than
/// the method. The curve is tested on the median of five captures, which
/// exceeds 2% with probability Σ_{k≥3} C(5,k) p^k (1−p)^(5−k) ≈ 2% at
/// p = 11/84; the merge on each capture.
#[test]
fn lambda_auto_picks_a_curve_as_good_as_the_default() {
    let mut errors = Vec::new();
    for seed in 1..=5 {
        let (stack, truth, _d) = paper_capture_seeded(seed);
        let (samples, r, report) = recover_at(&stack, Lambda::Auto);
        let (err, _) = response_error(&r, &truth, &samples, 10, 245);
        let map = merge_stack(&stack, &r, &MergeOptions::default()).unwrap();
        let [(median, p95), _] = floor_ratios(&stack, &truth, &map);
        eprintln!(
            "seed {seed}: λ auto = {:?}: curve error {err:.4}; merge / floor: median {median:.3}, p95 {p95:.3}",
            report.lambda
        );
        assert!(
            median <= 1.1 && p95 <= 1.1,
            "seed {seed}: median {median:.3} p95 {p95:.3} at λ = {:?}",
            report.lambda
        );
        errors.push(err);
    }
    errors.sort_by(f64::total_cmp);
    assert!(errors[2] < 0.02, "median curve error {:.4} of {errors:?}", errors[2]);
}

/// The variance channel is honest: each pixel's error against the truth over
/// its own reported σ (both after the one scale per channel) is |N(0, 1)|,
/// median 0.674 and 95th percentile 1.960, so a user can trust σ as an error
/// bar. Over-stated σ would make these ratios small, under-stated large.
#[test]
fn the_variance_channel_predicts_the_error() {
    let (stack, truth, _d) = paper_capture();
    let (_, r, _) = recover_default(&stack);
    let map = merge_stack(&stack, &r, &MergeOptions::default()).unwrap();
    let z: Vec<f64> = scored_pixels(&map, &truth)
        .iter()
        .map(|p| {
            let sigma = (map.variance[p.pixel][p.channel] as f64).sqrt() / p.scale;
            p.rel_error * p.truth / sigma
        })
        .collect();
    let (median, p95) = over_half_normal(z);
    eprintln!("|error| / reported σ over |N(0,1)|: median {median:.3}, p95 {p95:.3}");
    assert!(
        (0.9..=1.1).contains(&median) && (0.9..=1.15).contains(&p95),
        "median {median:.3} p95 {p95:.3}"
    );
}
