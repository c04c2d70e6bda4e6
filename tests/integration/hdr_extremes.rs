//! HDR at the extremes: exposure range, dynamic range, thin and
//! degenerate stacks, bad input, regularisation, 16-bit input. Stacks are
//! synthetic and noise-free, rendered through a known curve, so the truth is
//! exact.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use lightprobe::hdr::debevec::{self, Lambda, Weighting};
use lightprobe::hdr::merge::{merge_stack, MergeOptions};
use lightprobe::hdr::pipeline::{recover_response, Method, RecoverOptions};
use lightprobe::hdr::samples::Samples;
use lightprobe::hdr::stack::ExposureStack;
use lightprobe::hdr::Response;
use lightprobe::image::Frame;
use lightprobe::image::{RadianceMap, FLAG_CLIPPED, FLAG_DARK};
use lightprobe::io::png::write_frame_png;

pub(crate) const W: u32 = 160;
pub(crate) const H: u32 = 80;

/// Radiance spanning `decades` decades from `from`, every pixel a distinct
/// value (raster order), so every code is exercised.
pub(crate) fn ramp_from(from: f64, decades: f64) -> Vec<f64> {
    (0..W * H)
        .map(|p| 10f64.powf(from + decades * (p as f64 + 0.5) / (W * H) as f64))
        .collect()
}

pub(crate) fn ramp(decades: f64) -> Vec<f64> {
    ramp_from(-3.0, decades)
}

pub(crate) fn gamma(x: f64) -> f64 {
    x.clamp(0.0, 1.0).powf(1.0 / 2.2)
}

/// Writes one PNG per time and an exposure list; returns the list's path.
pub(crate) fn write_stack(dir: &Path, radiance: &[f64], times: &[f64], bits: u8, curve: fn(f64) -> f64) -> PathBuf {
    let lines: Vec<(f64, String)> = times.iter().map(|t| (*t, format!("{t:e}"))).collect();
    write_stack_as(dir, radiance, &lines, bits, curve)
}

/// [`write_stack`] with each frame's effective exposure and the list fields
/// that give it (`SECONDS [gain=G] [nd=T]`).
pub(crate) fn write_stack_as(
    dir: &Path,
    radiance: &[f64],
    frames: &[(f64, String)],
    bits: u8,
    curve: fn(f64) -> f64,
) -> PathBuf {
    let max = ((1u32 << bits) - 1) as f64;
    let mut list = String::from("# synthetic stack\n");
    for (j, (t, fields)) in frames.iter().enumerate() {
        let pixels = radiance
            .iter()
            .flat_map(|l| [(curve(l * t) * max).round() as u16; 3])
            .collect();
        let name = crate::common::write_synthetic_frame(dir, j, (W, H), bits, pixels);
        list += &format!("{name} {fields}\n");
    }
    let p = dir.join("list.txt");
    std::fs::write(&p, list).unwrap();
    p
}

pub(crate) fn true_response(bits: u8, curve_inv: fn(f64) -> f64) -> Response {
    Response::from_inverse(bits, curve_inv)
}

/// Relative errors of the green channel, sorted, over the pixels `keep`
/// admits, after one global scale (the median ratio) against `truth`.
pub(crate) fn scaled_errors(map: &RadianceMap, truth: &dyn Fn(usize) -> f64, keep: &dyn Fn(usize) -> bool) -> Vec<f64> {
    let idx: Vec<usize> = (0..map.pixels.len()).filter(|&i| keep(i)).collect();
    assert!(!idx.is_empty());
    let mut r: Vec<f64> = idx.iter().map(|&i| map.pixels[i][1] as f64 / truth(i)).collect();
    r.sort_by(f64::total_cmp);
    let s = r[r.len() / 2];
    let mut e: Vec<f64> = r.iter().map(|v| (v / s - 1.0).abs()).collect();
    e.sort_by(f64::total_cmp);
    e
}

/// Median relative error of unflagged pixels against `truth` after one global scale.
pub(crate) fn median_error(map: &RadianceMap, truth: &[f64]) -> f64 {
    let e = scaled_errors(map, &|i| truth[i], &|i| i < truth.len() && map.flags[i] == 0);
    e[e.len() / 2]
}

pub(crate) fn clean(map: &RadianceMap) {
    assert!(map.audit().is_none(), "{:?}", map.audit());
    for (i, p) in map.pixels.iter().enumerate() {
        assert!(p.iter().all(|v| *v > 0.0), "pixel {i} = {p:?}: never 0");
    }
}

/// Nine times from 1/8000 s to 30 s with unequal ratios (equal ones leave
/// the curve a periodic ambiguity that only the prior resolves).
fn extreme_times() -> Vec<f64> {
    let t: Vec<f64> = [0.0, 0.9, 2.1, 2.9, 4.2, 5.0, 6.1, 7.1, 8.0]
        .iter()
        .map(|k| (1.0 / 8000.0) * (240_000f64).powf(k / 8.0))
        .collect();
    assert!((t[0] - 1.0 / 8000.0).abs() < 1e-12 && (t[8] - 30.0).abs() < 1e-9);
    t
}

/// Recovery settings for these noise-free frames: the noise model says so
/// (the default sensor's noise would make the bias correction over-correct
/// near black).
fn noise_free() -> RecoverOptions {
    RecoverOptions {
        method: Method::Debevec {
            weighting: Weighting::Noise {
                full_well_e: 1e9,
                read_noise_e: 0.0,
            },
            lambda: Lambda::Fixed(debevec::DEFAULT_LAMBDA),
        },
        ..RecoverOptions::default()
    }
}

/// Worst |g − g_true| (ln, both pinned at code 128) over codes 10–245
/// against the gamma-2.2 truth, over the channels.
pub(crate) fn worst_code(r: &Response) -> f64 {
    let t = true_response(8, |y| y.powf(2.2));
    (0..3)
        .flat_map(|c| (10..=245).map(move |z| (c, z)))
        .map(|(c, z)| (r.log_exposure[c][z] - t.log_exposure[c][z]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn exposure_times_from_1_8000_s_to_30_s() {
    let d = tempfile::tempdir().unwrap();
    let times = extreme_times();
    let l = ramp(8.0);
    let stack = ExposureStack::read(&write_stack(d.path(), &l, &times, 8, gamma)).unwrap();
    let (r, _) = recover_response(&stack, &noise_free()).unwrap();
    let map = merge_stack(&stack, &r, &MergeOptions::default()).unwrap();
    clean(&map);
    let known = merge_stack(&stack, &true_response(8, |y| y.powf(2.2)), &MergeOptions::default()).unwrap();
    // Measured: 0.27% with the true curve and with the recovered one (worst code 0.21%).
    assert!(median_error(&known, &l) < 0.01, "{}", median_error(&known, &l));
    assert!(median_error(&map, &l) < 0.01, "{}", median_error(&map, &l));
    assert!(worst_code(&r) < 0.01, "worst code {}", worst_code(&r));
}

#[test]
fn dynamic_range_of_1e7_with_a_clipped_sun() {
    let d = tempfile::tempdir().unwrap();
    let mut l = ramp_from(-5.0, 9.0); // 1e-5 … 1e4
    for p in 0..20 {
        l[(H / 2 * W + p) as usize] = 1e9; // the sun: clipped even at 1/8000 s
    }
    let stack = ExposureStack::read(&write_stack(d.path(), &l, &extreme_times(), 8, gamma)).unwrap();
    let (r, _) = recover_response(&stack, &noise_free()).unwrap();
    let known = merge_stack(&stack, &true_response(8, |y| y.powf(2.2)), &MergeOptions::default()).unwrap();
    let map = merge_stack(&stack, &r, &MergeOptions::default()).unwrap();
    // Measured: 0.34% with the true curve, 0.35% recovered (worst code 0.35%).
    assert!(median_error(&known, &l) < 0.01, "{}", median_error(&known, &l));
    assert!(median_error(&map, &l) < 0.01, "{}", median_error(&map, &l));
    assert!(worst_code(&r) < 0.01, "worst code {}", worst_code(&r));
    clean(&map);
    let vals: Vec<f32> = (0..map.pixels.len())
        .filter(|&i| map.flags[i] == 0)
        .map(|i| map.pixels[i][1])
        .collect();
    let (lo, hi) = (
        vals.iter().cloned().fold(f32::MAX, f32::min),
        vals.iter().cloned().fold(0.0, f32::max),
    );
    assert!(hi / lo >= 1e7, "measured dynamic range {:.2e}", hi / lo);
    let sun = (H / 2 * W) as usize;
    assert_eq!(map.flags[sun] & FLAG_CLIPPED, FLAG_CLIPPED);
    assert!(
        map.pixels[sun][1] >= hi,
        "the sun's lower bound {} must exceed every measured value {hi}",
        map.pixels[sun][1]
    );
}

#[test]
fn a_single_frame_needs_a_known_response_and_then_merges() {
    let d = tempfile::tempdir().unwrap();
    let l = ramp(2.0);
    let stack = ExposureStack::read(&write_stack(d.path(), &l, &[0.5], 8, gamma)).unwrap();
    let e = recover_response(&stack, &RecoverOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("one frame") && e.contains("--response"), "{e}");
    let map = merge_stack(&stack, &true_response(8, |y| y.powf(2.2)), &MergeOptions::default()).unwrap();
    clean(&map);
    // One frame: a measured pixel used it, a bounded one did not.
    for (i, (&v, &f)) in map.valid.iter().zip(&map.flags).enumerate() {
        assert_eq!(v, if f == 0 { 1 } else { 0 }, "pixel {i}: valid {v}, flags {f}");
    }
    assert!(map.flags.iter().filter(|&&f| f == 0).count() > (W * H / 2) as usize);
}

#[test]
fn two_frames_with_the_same_time_average_and_halve_the_variance() {
    let d = tempfile::tempdir().unwrap();
    let l = ramp(2.0);
    let one = ExposureStack::read(&write_stack(d.path(), &l, &[0.5], 8, gamma)).unwrap();
    let d2 = tempfile::tempdir().unwrap();
    let two = ExposureStack::read(&write_stack(d2.path(), &l, &[0.5, 0.5], 8, gamma)).unwrap();
    let e = recover_response(&two, &RecoverOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("same exposure"), "{e}");
    let r = true_response(8, |y| y.powf(2.2));
    let (m1, m2) = (
        merge_stack(&one, &r, &MergeOptions::default()).unwrap(),
        merge_stack(&two, &r, &MergeOptions::default()).unwrap(),
    );
    clean(&m2);
    let i = (H / 2 * W + W / 2) as usize;
    assert_eq!((m1.valid[i], m2.valid[i]), (1, 2));
    assert!((m1.pixels[i][1] - m2.pixels[i][1]).abs() <= 1e-6 * m1.pixels[i][1]);
    assert!(
        (m2.variance[i][1] / m1.variance[i][1] - 0.5).abs() < 1e-3,
        "{} vs {}",
        m2.variance[i][1],
        m1.variance[i][1]
    );
}

#[test]
fn every_frame_clipped_gives_flagged_lower_bounds_every_frame_black_upper_bounds() {
    let r = true_response(8, |y| y.powf(2.2));
    let d = tempfile::tempdir().unwrap();
    let bright = vec![1e6; (W * H) as usize];
    let stack = ExposureStack::read(&write_stack(d.path(), &bright, &[0.01, 0.1], 8, gamma)).unwrap();
    let map = merge_stack(&stack, &r, &MergeOptions::default()).unwrap();
    clean(&map);
    assert!(map.flags.iter().all(|f| f & FLAG_CLIPPED != 0));
    // The bound is the radiance at which the shortest frame clips: code 255
    // begins at 254.5 / 255 of full scale, x = (254.5 / 128)^2.2 against the
    // middle code, over 0.01 s (the clip level, 98%, would be 4.3% low).
    let bound_is = |map: &RadianceMap, want: f64| {
        assert!(
            (map.pixels[0][1] as f64 / want - 1.0).abs() < 1e-5,
            "{} vs {want}",
            map.pixels[0][1]
        );
    };
    bound_is(&map, 128.0 * (254.5f64 / 128.0).powf(2.2) / 0.01);
    // Its variance is the bound's own uncertainty: a measurement's at full
    // scale under the default noise model (1/11760 shot, the top code's
    // quantum 2.2/255): σ = 0.96%.
    let rel = (map.variance[0][1] as f64).sqrt() / map.pixels[0][1] as f64;
    assert!((rel - 0.0096).abs() < 0.0005, "σ/bound = {rel}");
    let d = tempfile::tempdir().unwrap();
    let black = vec![0.0; (W * H) as usize];
    let stack = ExposureStack::read(&write_stack(d.path(), &black, &[0.01, 0.1], 8, gamma)).unwrap();
    let map = merge_stack(&stack, &r, &MergeOptions::default()).unwrap();
    clean(&map);
    assert!(map.flags.iter().all(|f| f & FLAG_DARK != 0));
    assert!(map.valid.iter().all(|&v| v == 0));
    // The bound is the dark level at the longest exposure: x_dark / 0.1, with
    // the dark code round(0.01 · 255) = 3.
    bound_is(&map, 128.0 * r.exposure(1, 3) / 0.1);
    let e = recover_response(&stack, &RecoverOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("clipped or black"), "{e}");
}

#[test]
fn mismatched_sizes_and_corrupt_pngs_are_clear_errors() {
    let d = tempfile::tempdir().unwrap();
    let list = write_stack(d.path(), &ramp(2.0), &[0.1, 0.4], 8, gamma);
    let small = Frame {
        seq: 0,
        timestamp: Duration::ZERO,
        width: 10,
        height: 10,
        bit_depth: 8,
        pixels: vec![9; 300],
        reported: None,
    };
    write_frame_png(&d.path().join("f1.png"), &small).unwrap();
    let stack = ExposureStack::read(&list).unwrap();
    let e = merge_stack(&stack, &true_response(8, |y| y.powf(2.2)), &MergeOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("f1.png") && e.contains("same size"), "{e}");
    std::fs::write(d.path().join("f1.png"), b"\x89PNG\r\n\x1a\nbroken").unwrap();
    let e = recover_response(&stack, &RecoverOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("f1.png") && e.contains("not a readable PNG"), "{e}");
    // Through the CLI: bad times name the line, and the exit code is non-zero.
    std::fs::write(d.path().join("bad.txt"), "f0.png 0.1\nf1.png -2\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(["merge", "--list"])
        .arg(d.path().join("bad.txt"))
        .arg("--out")
        .arg(d.path().join("o.exr"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 2") && err.contains("exposure time"), "{err}");
    assert!(!d.path().join("o.exr").exists());
}

#[test]
fn lambda_zero_and_a_million_give_finite_monotone_accurate_curves() {
    let d = tempfile::tempdir().unwrap();
    let times = [1.0 / 200.0, 1.0 / 100.0, 1.0 / 30.0, 0.5, 1.0, 2.0];
    let stack = ExposureStack::read(&write_stack(d.path(), &ramp(5.0), &times, 8, gamma)).unwrap();
    let images: Vec<_> = (0..times.len()).map(|i| stack.load(i, None).unwrap()).collect();
    let s = Samples::select(&images, &times, 2000);
    for lam in [0.0, 1e6] {
        let (r, rep) = debevec::recover(&s, Weighting::Hat, Lambda::Fixed(lam)).unwrap();
        // λ = 0 keeps a vanishing coupling (1e-6) so that codes no sample hit
        // are interpolated; it fits the rounding (measured 1.9%, 13 codes
        // projected to monotone). λ = 1e6 forces the prior's null space, which
        // holds a gamma (a line in ln z): measured 0.42%.
        let limit = if lam == 0.0 { 0.03 } else { 0.01 };
        assert!(worst_code(&r) < limit, "λ = {lam}: worst code {}", worst_code(&r));
        for g in &r.log_exposure {
            assert!(g.iter().all(|v| v.is_finite()), "λ = {lam}");
            assert!(g.windows(2).all(|w| w[0] <= w[1]), "λ = {lam}: not monotone");
        }
        assert!(rep.condition.iter().all(|c| c.is_finite()), "λ = {lam}: {rep:?}");
    }
}

#[test]
fn sixteen_bit_input_recovers_and_merges() {
    let d = tempfile::tempdir().unwrap();
    let l = ramp(4.0);
    // The paper's stops: uneven ratios. (Exactly equal ratios — 10×, 10×,
    // 10× — leave the curve undetermined up to a periodic function of ln z,
    // Grossberg & Nayar's ambiguity; smoothness alone does not pin it.)
    let times = [1.0 / 200.0, 1.0 / 100.0, 1.0 / 30.0, 0.5, 1.0, 2.0];
    let stack = ExposureStack::read(&write_stack(d.path(), &l, &times, 16, |x| x.clamp(0.0, 1.0))).unwrap();
    let opts = RecoverOptions {
        method: Method::Debevec {
            weighting: Weighting::Hat,
            lambda: Lambda::Fixed(debevec::DEFAULT_LAMBDA),
        },
        samples: 4000,
    };
    let (r, _) = recover_response(&stack, &opts).unwrap();
    assert_eq!(r.codes(), 65536);
    let map = merge_stack(&stack, &r, &MergeOptions::default()).unwrap();
    clean(&map);
    assert!(median_error(&map, &l) < 0.03, "{}", median_error(&map, &l));
    let linear = merge_stack(&stack, &Response::linear(16), &MergeOptions::default()).unwrap();
    assert!(median_error(&linear, &l) < 0.002, "{}", median_error(&linear, &l));
}

#[test]
fn the_in_cache_and_streaming_merges_agree_exactly() {
    use lightprobe::hdr::merge::{merge_streaming, MergeWeighting};
    let d = tempfile::tempdir().unwrap();
    let mut l = ramp_from(-4.0, 7.0);
    l[5] = 1e9; // clipped everywhere
    l[6] = 0.0; // dark everywhere
                // Six frames (one kernel block) and eleven (a block of 8 and one of 3).
    let six = vec![1.0 / 200.0, 1.0 / 100.0, 1.0 / 30.0, 0.5, 1.0, 2.0];
    let eleven: Vec<f64> = (0..11).map(|k| 2f64.powi(k - 8)).collect();
    let r = true_response(8, |y| y.powf(2.2));
    for (times, weighting) in [
        (&six, MergeWeighting::default()),
        (&six, MergeWeighting::Hat),
        (&eleven, MergeWeighting::default()),
    ] {
        let dir = d.path().join(times.len().to_string());
        std::fs::create_dir_all(&dir).unwrap();
        let stack = ExposureStack::read(&write_stack(&dir, &l, times, 8, gamma)).unwrap();
        let opts = MergeOptions {
            weighting,
            ..MergeOptions::default()
        };
        let (a, b) = (
            merge_stack(&stack, &r, &opts).unwrap(),
            merge_streaming(&stack, &r, &opts).unwrap(),
        );
        assert_eq!(a, b, "{weighting:?}");
        assert_eq!(a.flags[5], FLAG_CLIPPED);
        assert_eq!(a.flags[6], FLAG_DARK);
    }
}

#[test]
fn merge_compression_changes_the_file_not_the_map() {
    let d = tempfile::tempdir().unwrap();
    let times = [1.0 / 200.0, 1.0 / 30.0, 0.5, 2.0];
    let list = write_stack(d.path(), &ramp(4.0), &times, 8, gamma);
    let run = |out: &str, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_lightprobe"))
            .args(["merge", "--list"])
            .arg(&list)
            .arg("--out")
            .arg(d.path().join(out))
            .args(extra)
            .output()
            .unwrap()
    };
    assert!(run("piz.exr", &[]).status.success());
    let out = run("rle.exr", &["--compression", "rle"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let piz = lightprobe::io::exr::read_radiance_exr(&d.path().join("piz.exr")).unwrap();
    let rle = lightprobe::io::exr::read_radiance_exr(&d.path().join("rle.exr")).unwrap();
    assert_eq!(piz, rle, "the compressions are lossless");
    // A .hdr has no compression to choose: refused before any work, nothing written.
    let out = run("o.hdr", &["--compression", "none"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--compression apply to .exr"), "{err}");
    assert!(!d.path().join("o.hdr").exists());
}
