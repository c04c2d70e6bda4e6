//! Deep codes (10 to 16 bits), noise-free and noisy, through a gamma-2.2
//! curve and a linear sensor, recovered and merged with the defaults (the
//! model the data choose) and scored against the same merge with the true
//! curve: the quantisation-and-noise floor.

use std::path::{Path, PathBuf};

use lightprobe::hdr::merge::{merge_stack, MergeOptions};
use lightprobe::hdr::pipeline::{stack_to_radiance, RecoverOptions};
use lightprobe::hdr::stack::ExposureStack;
use lightprobe::hdr::Response;
use lightprobe::image::RadianceMap;
use lightprobe::rng::Rng;

const W: u32 = 320;
const H: u32 = 240;

/// Five frames, 1 ms to 10 s.
const TIMES: [f64; 5] = [1e-3, 1e-2, 1e-1, 1.0, 10.0];

/// The paper's six stops.
const PAPER: [f64; 6] = [1.0 / 200.0, 1.0 / 100.0, 1.0 / 30.0, 0.5, 1.0, 2.0];

/// Electrons at full scale and read noise of the noisy stacks.
const FULL_WELL_E: f64 = 20_000.0;
const READ_NOISE_E: f64 = 3.0;

/// Radiance over seven decades from 1e−5, each pixel its own value.
fn radiance() -> Vec<f64> {
    (0..W * H)
        .map(|p| 10f64.powf(-5.0 + 7.0 * (p as f64 + 0.5) / (W * H) as f64))
        .collect()
}

/// The stack's frames, `bits` significant bits left-aligned in 16 as the
/// project's PNGs store them, through `curve` (on [0, 1]); `noisy` adds
/// shot and read noise in electrons before the curve.
fn write_stack(dir: &Path, bits: u8, curve: fn(f64) -> f64, noisy: bool) -> PathBuf {
    write_stack_at(dir, &TIMES, bits, curve, noisy)
}

fn write_stack_at(dir: &Path, times: &[f64], bits: u8, curve: fn(f64) -> f64, noisy: bool) -> PathBuf {
    let max = ((1u32 << bits) - 1) as f64;
    let mut rng = Rng::new(23);
    let mut list = String::new();
    for (j, t) in times.iter().enumerate() {
        let pixels = radiance()
            .iter()
            .flat_map(|l| {
                let mut x = l * t;
                if noisy {
                    let e = x.min(1.5) * FULL_WELL_E;
                    x = (e + e.sqrt() * rng.normal() + READ_NOISE_E * rng.normal()) / FULL_WELL_E;
                }
                let z = (curve(x.clamp(0.0, 1.0)) * max).round() as u16;
                [z; 3]
            })
            .collect();
        let name = crate::common::write_synthetic_frame(dir, j, (W, H), bits, pixels);
        list += &format!("{name} {t:e}\n");
    }
    let p = dir.join("list.txt");
    std::fs::write(&p, list).unwrap();
    p
}

fn gamma(x: f64) -> f64 {
    x.powf(1.0 / 2.2)
}

fn linear(x: f64) -> f64 {
    x
}

/// Median, 95th percentile and worst relative error of the green channel
/// over pixels the merge did not flag, after one global scale (the median
/// ratio), against the radiance.
fn errors(map: &RadianceMap) -> [f64; 3] {
    let truth = radiance();
    let well = (0..truth.len()).filter(|&i| map.flags[i] == 0).count();
    assert!(well > truth.len() / 2, "most pixels are well exposed somewhere");
    let e = crate::hdr_extremes::scaled_errors(map, &|i| truth[i], &|i| map.flags[i] == 0);
    [e[e.len() / 2], e[e.len() * 95 / 100], e[e.len() - 1]]
}

/// Recovers and merges with the defaults, and merges with the true curve;
/// returns (ours, floor, the choice's line ending in the model, warnings).
fn run(
    bits: u8,
    curve: fn(f64) -> f64,
    inverse: fn(f64) -> f64,
    noisy: bool,
) -> ([f64; 3], [f64; 3], String, Vec<String>) {
    let d = tempfile::tempdir().unwrap();
    let stack = ExposureStack::read(&write_stack(d.path(), bits, curve, noisy)).unwrap();
    let t = std::time::Instant::now();
    let made = stack_to_radiance(&stack, None, &RecoverOptions::default(), &MergeOptions::default()).unwrap();
    let (map, r, rep) = (made.map, made.response, made.report);
    let rep = rep.unwrap();
    println!(
        "{bits}-bit: {} in {:.0} ms (recovery {:.1} ms)",
        rep.model,
        t.elapsed().as_secs_f64() * 1e3,
        rep.elapsed.as_secs_f64() * 1e3
    );
    assert_eq!(r.codes(), 65536);
    let truth = Response::from_inverse(16, inverse);
    let floor = merge_stack(&stack, &truth, &MergeOptions::default()).unwrap();
    let warnings = rep.warnings.clone();
    (
        errors(&map),
        errors(&floor),
        rep.choice.unwrap_or_default() + &rep.model,
        warnings,
    )
}

fn check(bits: u8, curve: fn(f64) -> f64, inverse: fn(f64) -> f64, noisy: bool, model: &str) {
    let (ours, floor, why, warnings) = run(bits, curve, inverse, noisy);
    // A deep curve that is not linear is worth a warning; a linear one not.
    assert_eq!(warnings.is_empty(), model == "linear", "{warnings:?}");
    println!("{bits}-bit noisy={noisy}: ours {ours:?}, floor {floor:?}; {why}");
    assert!(why.ends_with(model), "{bits}-bit: chose {why}, not {model}");
    for k in 0..2 {
        assert!(
            ours[k] <= 2.0 * floor[k] + 1e-6,
            "{bits}-bit noisy={noisy}: {ours:?} vs floor {floor:?}"
        );
    }
}

#[test]
fn deep_gamma_stacks_reach_the_floor() {
    for bits in [10u8, 12, 14, 16] {
        check(bits, gamma, |y| y.powf(2.2), false, "spline/1");
    }
    check(16, gamma, |y| y.powf(2.2), true, "spline/1");
}

#[test]
fn deep_linear_stacks_are_found_linear() {
    for bits in [10u8, 12, 14, 16] {
        check(bits, linear, |y| y, false, "linear");
    }
    check(16, linear, |y| y, true, "linear");
}

/// sRGB's toe and shoulder at 16 bits on the paper's six stops: the spline
/// bends at the toe's joint (code 2651), so it stays above the floor
/// (measured: median 3.2e−5 against 1.3e−5, p95 0.29% against 0.017%), but
/// far under the free-form curve's ±1.3% ripple.
#[test]
fn deep_srgb_on_the_papers_stops() {
    let d = tempfile::tempdir().unwrap();
    let stack = ExposureStack::read(&write_stack_at(
        d.path(),
        &PAPER,
        16,
        lightprobe::units::srgb_encode,
        false,
    ))
    .unwrap();
    let made = stack_to_radiance(&stack, None, &RecoverOptions::default(), &MergeOptions::default()).unwrap();
    let (map, rep) = (made.map, made.report);
    let rep = rep.unwrap();
    let e = errors(&map);
    let floor = errors(&merge_stack(&stack, &Response::from_inverse(16, srgb_inv), &MergeOptions::default()).unwrap());
    println!("{}: {e:?}, floor {floor:?}", rep.model);
    assert!(rep.model.starts_with("spline/"), "{}", rep.model);
    assert!(e[0] < 4.0 * floor[0] && e[1] < 0.005, "{e:?} vs floor {floor:?}");
}

/// sRGB's decoding (IEC 61966-2-1).
fn srgb_inv(y: f64) -> f64 {
    if y <= 0.04045 {
        y / 12.92
    } else {
        ((y + 0.055) / 1.055).powf(2.4)
    }
}
