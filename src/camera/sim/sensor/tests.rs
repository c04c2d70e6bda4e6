//! The response curves, saturation and the noise floors.

use super::*;

#[test]
fn response_curves_invert_and_are_monotone() {
    for r in [
        ResponseCurve::Linear,
        ResponseCurve::Gamma { gamma: 2.2 },
        ResponseCurve::default(),
    ] {
        assert_eq!(r.forward(0.0), 0.0);
        assert!((r.forward(1.0) - 1.0).abs() < 1e-12);
        let mut prev = -1.0;
        for i in 0..=1000 {
            let x = i as f64 / 1000.0;
            let y = r.forward(x);
            assert!(y > prev, "{r:?} not monotone at {x}");
            prev = y;
            assert!((r.inverse(y) - x).abs() < 1e-9, "{r:?} inverse at {x}");
        }
    }
}

#[test]
fn full_well_saturates_to_max_code() {
    let s = SensorParams::default();
    let mut rng = Rng::new(1);
    for _ in 0..100 {
        assert_eq!(s.sample(1e9, 1.0, &mut rng), 255);
    }
    let quiet = SensorParams {
        read_noise_e: 0.0,
        ..Default::default()
    };
    assert_eq!(quiet.sample(0.0, 1.0, &mut rng), 0);
}

/// The sample mean of estimates of `l`, and their standard deviation over `l`.
fn mean_and_relative_sd(est: &[f64], l: f64) -> (f64, f64) {
    let n = est.len() as f64;
    let mean = est.iter().sum::<f64>() / n;
    (
        mean,
        (est.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() / l,
    )
}

#[test]
fn photon_noise_floor_is_what_the_electron_counts_reach() {
    // The efficient estimate from raw counts, l̂ = Σ e_j / Σ k_j, reaches
    // the floor; a frame that clips adds nothing.
    let s = SensorParams::default();
    let (l, c) = (0.05, 1);
    let frames = [(0.5, 1.0, 1.0), (1.0, 1.0, 1.0), (2.0, 0.5, 2.0)];
    let floor = s.photon_noise_floor(l, c, &frames).unwrap();
    let k: Vec<f64> = frames
        .iter()
        .map(|&(t, tr, _)| s.mean_electrons(1.0, c, t, tr))
        .collect();
    let mut rng = Rng::new(7);
    let n = 20_000;
    let est: Vec<f64> = (0..n)
        .map(|_| k.iter().map(|&k| rng.poisson(l * k)).sum::<f64>() / k.iter().sum::<f64>())
        .collect();
    let (_, sd) = mean_and_relative_sd(&est, l);
    assert!(
        (sd / floor - 1.0).abs() < 0.03,
        "Monte Carlo {sd:.5} against the floor {floor:.5}"
    );
    let with_clipped = [frames.as_slice(), &[(2000.0, 1.0, 1.0)]].concat();
    assert_eq!(s.photon_noise_floor(l, c, &with_clipped), Some(floor));
    assert_eq!(s.photon_noise_floor(1e6, c, &frames), None);
}

#[test]
fn noise_model_floor_is_what_the_oracle_merge_of_codes_reaches() {
    // Codes drawn by the sensor itself, linearised through the true curve
    // and combined with the floor's own inverse-variance weights.
    let s = SensorParams::default();
    let (l, c) = (0.0556, 1);
    let frames = [(0.01, 1.0, 1.0), (0.1, 1.0, 1.0), (1.0, 1.0, 1.0)];
    let floor = s.noise_model_floor(l, c, &frames).unwrap();
    let photon = s.photon_noise_floor(l, c, &frames).unwrap();
    assert!(floor > photon, "{floor} against {photon}");
    let w: Vec<f64> = frames
        .iter()
        .map(|f| s.noise_model_floor(l, c, &[*f]).unwrap().powi(-2))
        .collect();
    let full = s.adc_full_scale_e();
    // Both samplers reach it: the exact one and the fast one.
    let fast = super::fast::FastSensor::new(&s);
    for model in [SensorModel::Exact, SensorModel::Fast] {
        let mut rng = Rng::new(11);
        let mut code = |lambda: f64, g: f64| match model {
            SensorModel::Exact => s.sample(lambda, g, &mut rng),
            SensorModel::Fast => {
                let mut out = [0u16];
                fast.row(&[lambda], g, &mut rng, &mut out);
                out[0]
            }
        };
        let n = 20_000;
        let est: Vec<f64> = (0..n)
            .map(|_| {
                let mut acc = 0.0;
                for (&(t, tr, g), w) in frames.iter().zip(&w) {
                    let k = s.mean_electrons(1.0, c, t, tr);
                    let code = code(l * k, g) as f64;
                    acc += w * s.response.inverse(code / s.max_code() as f64) * full / g / k;
                }
                acc / w.iter().sum::<f64>()
            })
            .collect();
        let (mean, sd) = mean_and_relative_sd(&est, l);
        assert!(
            (mean / l - 1.0).abs() < 0.01,
            "{model:?} unbiased: mean {mean} against {l}"
        );
        assert!(
            (sd / floor - 1.0).abs() < 0.05,
            "{model:?}: Monte Carlo {sd:.5} against the floor {floor:.5}"
        );
    }
}

#[test]
fn validation_names_the_key() {
    let s = SensorParams {
        output_bits: 9,
        ..Default::default()
    };
    assert_eq!(s.validate().unwrap_err().0, "output_bits");
    let s = SensorParams {
        response: ResponseCurve::Gamma { gamma: -1.0 },
        ..Default::default()
    };
    assert_eq!(s.validate().unwrap_err().0, "response");
}
