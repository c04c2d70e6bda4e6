//! The fast sampler against the exact one, per pixel: the mean, variance and
//! third central moment of the codes, within a computed multiple of their
//! Monte Carlo standard errors.
//!
//! Each comparison is a two-sample z-test of one moment: |m̂_fast − m̂_exact|
//! against z · √(se_fast² + se_exact²), with the asymptotic standard errors
//! of the sample moments (Kendall & Stuart, *The Advanced Theory of
//! Statistics* I, §10.5): se(mean)² = μ₂/n, se(m₂)² = (μ₄ − μ₂²)/n,
//! se(m₃)² = (μ₆ − μ₃² − 6μ₄μ₂ + 9μ₂³)/n, μ_k the central moments, estimated
//! from the sample. z is the Bonferroni bound for K comparisons at a family
//! error rate α: P(|Z| > z) < 2φ(z)/z (Mills' ratio) = α/K, solved for z.
//! The third moment is what tells a Poisson from a normal of the same mean
//! and variance (κ₃ = λ against 0), so it is what catches a misplaced switch.

use rayon::prelude::*;

use super::FastSensor;
use crate::camera::sim::sensor::{ResponseCurve, SensorParams};
use crate::rng::{Rng, POISSON_NORMAL_LIMIT};

/// Central moments of a sample of codes.
#[derive(Debug)]
struct Moments {
    n: f64,
    mean: f64,
    /// μ₂, μ₃, μ₄, μ₆.
    mu: [f64; 4],
}

impl Moments {
    fn of(codes: &[u16]) -> Moments {
        let n = codes.len() as f64;
        let mean = codes.iter().map(|&c| c as f64).sum::<f64>() / n;
        let mut mu = [0.0; 4];
        for &c in codes {
            let d = c as f64 - mean;
            let d2 = d * d;
            mu[0] += d2;
            mu[1] += d2 * d;
            mu[2] += d2 * d2;
            mu[3] += d2 * d2 * d2;
        }
        Moments {
            n,
            mean,
            mu: mu.map(|m| m / n),
        }
    }

    /// (estimate, squared standard error) of the mean, μ₂ and μ₃.
    fn estimates(&self) -> [(f64, f64); 3] {
        let [m2, m3, m4, m6] = self.mu;
        [
            (self.mean, m2 / self.n),
            (m2, (m4 - m2 * m2).max(0.0) / self.n),
            (
                m3,
                (m6 - m3 * m3 - 6.0 * m4 * m2 + 9.0 * m2 * m2 * m2).max(0.0) / self.n,
            ),
        ]
    }
}

/// The z with 2φ(z)/z = α/K: a Bonferroni bound over K two-sided tests at
/// family error rate α (bisection; 2φ(z)/z falls monotonically for z > 0).
fn bonferroni_z(alpha: f64, k: usize) -> f64 {
    let target = alpha / k as f64;
    let tail = |z: f64| 2.0 * (-0.5 * z * z).exp() / ((2.0 * std::f64::consts::PI).sqrt() * z);
    let (mut lo, mut hi) = (0.5, 40.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if tail(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

/// `n` codes at mean electrons `lambda` and `gain`, from the exact sampler
/// (`fast` = None) or the fast one (in rows of a frame's length, as
/// frames are drawn), on their own stream.
fn draw(s: &SensorParams, fast: Option<&FastSensor>, lambda: f64, gain: f64, n: usize, seed: u64) -> Vec<u16> {
    let mut rng = Rng::stream(seed, fast.is_some() as u64, 0);
    match fast {
        None => (0..n).map(|_| s.sample(lambda, gain, &mut rng)).collect(),
        Some(f) => {
            let mut codes = vec![0u16; n];
            for chunk in codes.chunks_mut(3 * 1280) {
                f.row(&vec![lambda; chunk.len()], gain, &mut rng, chunk);
            }
            codes
        }
    }
}

/// One fast code.
fn one(fast: &FastSensor, lambda: f64, gain: f64, rng: &mut Rng) -> u16 {
    let mut code = [0u16];
    fast.row(&[lambda], gain, rng, &mut code);
    code[0]
}

const MOMENTS: [&str; 3] = ["mean", "variance", "third moment"];

/// Compares the two samplers at one (λ, gain); `Err` names each moment that
/// differs by more than `z` standard errors.
fn compare(
    s: &SensorParams,
    fast: &FastSensor,
    lambda: f64,
    gain: f64,
    n: usize,
    z: f64,
    seed: u64,
) -> Result<(), String> {
    let exact = Moments::of(&draw(s, None, lambda, gain, n, seed));
    let quick = Moments::of(&draw(s, Some(fast), lambda, gain, n, seed));
    let mut bad = Vec::new();
    for ((name, (a, va)), (b, vb)) in MOMENTS.iter().zip(exact.estimates()).zip(quick.estimates()) {
        let se = (va + vb).sqrt();
        if (a - b).abs() > z * se {
            bad.push(format!(
                "{name}: exact {a:.4}, fast {b:.4}, {:.1} se",
                (a - b).abs() / se
            ));
        }
    }
    if bad.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "λ = {lambda}, gain {gain}, {:?}: {}",
            s.response,
            bad.join("; ")
        ))
    }
}

fn curves() -> [ResponseCurve; 4] {
    [
        ResponseCurve::Srgb,
        ResponseCurve::Linear,
        ResponseCurve::Gamma { gamma: 2.2 },
        ResponseCurve::Film {
            gamma: 2.2,
            shoulder: 0.6,
        },
    ]
}

#[test]
fn bonferroni_z_is_the_mills_bound() {
    // One test at 5%: 2φ(z)/z = 0.05 at z ≈ 2.07 (just above the exact 1.96).
    let z = bonferroni_z(0.05, 1);
    assert!((2.0..2.1).contains(&z), "{z}");
    assert!(bonferroni_z(1e-3, 1000) > bonferroni_z(1e-3, 10));
}

#[test]
fn fast_codes_match_exact_codes_over_light_gain_curve_and_bits() {
    // λ from dark through the switch at λ* = 30 and the ADC's full scale
    // (11 760 e⁻ at gain 1) to the full well (12 000) and far beyond;
    // gain 0.6 puts the well's clip below the ADC's full scale, so that the
    // band around W shows in the codes.
    let lambdas = [
        0.0, 0.4, 3.0, 12.0, 29.0, 31.0, 45.0, 200.0, 2000.0, 9000.0, 11_700.0, 11_950.0, 12_000.0, 12_100.0, 12_600.0,
        13_500.0, 40_000.0,
    ];
    let gains = [0.6, 1.0, 4.0];
    let mut cells = Vec::new();
    for response in curves() {
        for output_bits in [8, 16] {
            let s = SensorParams {
                response: response.clone(),
                output_bits,
                ..Default::default()
            };
            for &gain in &gains {
                for &lambda in &lambdas {
                    cells.push((s.clone(), gain, lambda));
                }
            }
        }
    }
    let z = bonferroni_z(1e-3, cells.len() * MOMENTS.len());
    let failures: Vec<String> = cells
        .par_iter()
        .enumerate()
        .filter_map(|(i, (s, gain, lambda))| compare(s, &FastSensor::new(s), *lambda, *gain, 50_000, z, i as u64).err())
        .collect();
    assert!(failures.is_empty(), "z = {z:.2}:\n{}", failures.join("\n"));
}

/// A sensor whose codes show the electron distribution's shape: little read
/// noise, high gain (one electron ≈ 2.8 ADC codes), linear, 16-bit.
fn shape_sensor() -> SensorParams {
    SensorParams {
        read_noise_e: 1.0,
        response: ResponseCurve::Linear,
        output_bits: 16,
        ..Default::default()
    }
}

#[test]
fn the_switch_to_one_normal_is_where_the_exact_sampler_switches() {
    let s = shape_sensor();
    let fast = FastSensor::new(&s);
    let n = 200_000;
    let z = bonferroni_z(1e-3, 4 * MOMENTS.len());
    // Just below and just above λ*: the fast sampler agrees on both sides.
    for (i, lambda) in [0.98 * POISSON_NORMAL_LIMIT, 1.02 * POISSON_NORMAL_LIMIT]
        .into_iter()
        .enumerate()
    {
        compare(&s, &fast, lambda, 8.0, n, z, 100 + i as u64).unwrap();
    }
    // The same test catches a switch put anywhere else: too low (a normal
    // where the exact sampler still draws Poisson) or too high (Poisson where
    // it has already switched), each seen just above the earlier switch.
    for (i, (limit, lambda)) in [(10.0, 10.2), (90.0, 1.02 * POISSON_NORMAL_LIMIT)]
        .into_iter()
        .enumerate()
    {
        let bad = fast.clone().with_poisson_limit(limit);
        let err = compare(&s, &bad, lambda, 8.0, n, z, 200 + i as u64)
            .expect_err("a misplaced switch must show in the moments");
        assert!(err.contains("third moment"), "{err}");
    }
}

#[test]
fn saturation_darkness_and_nan_read_like_the_exact_sampler() {
    let mut rng = Rng::new(3);
    let s = SensorParams::default();
    let fast = FastSensor::new(&s);
    for lambda in [1e9, 5e4] {
        assert_eq!(one(&fast, lambda, 1.0, &mut rng), 255, "λ = {lambda}");
        assert_eq!(s.sample(lambda, 1.0, &mut rng), 255, "λ = {lambda}");
    }
    assert_eq!(one(&fast, f64::INFINITY, 1.0, &mut rng), 255);
    let quiet = SensorParams {
        read_noise_e: 0.0,
        output_bits: 16,
        ..Default::default()
    };
    let fast = FastSensor::new(&quiet);
    assert_eq!(one(&fast, 0.0, 1.0, &mut rng), 0);
    assert_eq!(one(&fast, -3.0, 1.0, &mut rng), 0);
    assert_eq!(one(&fast, f64::NAN, 1.0, &mut rng), 0);
    // With no read noise a saturated pixel at gain 0.6 reads the well
    // itself, W·s, as the exact sampler does.
    let (w, g) = (quiet.full_well_e, 0.6);
    let a = (w * fast.adc_scale(g)).round() / 4095.0;
    let want = (quiet.response.forward(a) * 65535.0).round() as u16;
    assert_eq!(one(&fast, 1e6, g, &mut rng), want);
    assert_eq!(quiet.sample(1e6, g, &mut rng), want);
}
