use super::*;

fn constant(w: u32, h: u32, v: [f32; 3]) -> LatLongMap {
    LatLongMap::new(w, h, vec![v; (w * h) as usize])
}

#[test]
fn a_uniform_relative_error_is_read_back_exactly() {
    let r = constant(64, 32, [1.0, 2.0, 4.0]);
    let a = constant(64, 32, [1.02, 2.04, 4.08]);
    let f = figures(&a, &r);
    // RMS of (0.02, 0.04, 0.08) over channels, over the mean (7/3).
    let want = ((0.02f64.powi(2) + 0.04f64.powi(2) + 0.08f64.powi(2)) / 3.0).sqrt() / (7.0 / 3.0);
    assert!((f.rms_over_mean - want).abs() < 1e-6, "{f:?} vs {want}");
    assert!((f.worst - 0.02).abs() < 1e-6, "{f:?}");
    assert_eq!(figures(&r, &r).rms_over_mean, 0.0);
    assert_eq!(figures(&r, &r).worst, 0.0);
}

#[test]
fn the_worst_direction_is_floored_at_a_tenth_of_the_mean() {
    // Reference 1 everywhere but one dark texel (0.001); the approximation
    // is 0.05 there: 0.049 off, against a floor of 0.1 × mean ≈ 0.1.
    let mut r = constant(64, 32, [1.0; 3]);
    let k = 10 * 64 + 5;
    r.pixels[k] = [0.001; 3];
    let mut a = r.clone();
    a.pixels[k] = [0.05; 3];
    let f = figures(&a, &r);
    let mean = {
        let (mut s, mut w) = (0.0, 0.0);
        r.texels().for_each(|t| {
            s += t.solid_angle * t.value[0] as f64;
            w += t.solid_angle;
        });
        s / w
    };
    let want = (0.05 - 0.001) / (FLOOR * mean);
    assert!((f.worst - want).abs() < 1e-5 * want, "{} vs {want}", f.worst);
    let at = r.texels().at(k).dir;
    assert!(DVec3::from_array(f.worst_normal).dot(at) > 1.0 - 1e-12);
}

#[test]
fn non_finite_or_mismatched_maps_fail_and_black_is_zero() {
    let r = constant(8, 4, [1.0; 3]);
    let mut a = r.clone();
    a.pixels[3] = [f32::NAN, 1.0, 1.0];
    let f = figures(&a, &r);
    assert!(f.rms_over_mean.is_infinite() && f.worst.is_infinite());
    assert!(!Targets::default().met(&f));
    assert_eq!(figures(&constant(8, 2, [1.0; 3]), &r), Figures::FAILED);
    let black = constant(8, 4, [0.0; 3]);
    assert_eq!(figures(&black, &black).rms_over_mean, 0.0);
    assert_eq!(figures(&black, &black).worst, 0.0);
    assert!(figures(&r, &black).worst.is_infinite());
    assert!(Targets { rms: 0.0, worst: 0.05 }.problem().is_some());
    assert!(Targets::default().problem().is_none());
}
