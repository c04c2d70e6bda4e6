//! `lightprobe response` and `lightprobe merge` end to end:
//! every recovery method through the CLI against a known curve, the
//! printed residual, conditioning and scale, the plot, and gain and ND
//! entering the merge as effective exposure — value and noise model.

use std::path::Path;
use std::process::{Command, Output};

use lightprobe::hdr::merge::{MergeOptions, MergeWeighting};
use lightprobe::hdr::Response;
use lightprobe::io::exr::read_radiance_exr;
use lightprobe::io::png::read_png;

use super::hdr_extremes::{clean, gamma, ramp, true_response, worst_code, write_stack, write_stack_as};

fn lightprobe(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

/// The three `/`-separated numbers after `key` in the report line.
fn triple_after(text: &str, key: &str) -> Vec<f64> {
    let rest = &text[text.find(key).unwrap_or_else(|| panic!("{key:?} not in {text}")) + key.len()..];
    let word = rest.split_whitespace().next().unwrap().trim_end_matches([',', ';']);
    word.split('/').map(|v| v.parse().unwrap_or(f64::NAN)).collect()
}

#[test]
fn response_cli_recovers_the_curve_with_each_method_and_reports_the_fit() {
    let d = tempfile::tempdir().unwrap();
    // The paper's stops: ratios of 2, 3.3 and 15 pin the curve (equal ratios
    // leave a periodic component that only a prior removes).
    let times = [1.0 / 200.0, 1.0 / 100.0, 1.0 / 30.0, 0.5, 1.0, 2.0];
    let list = write_stack(d.path(), &ramp(5.0), &times, 8, gamma);
    let list = list.to_str().unwrap();
    // The frames are noise-free: the noise model says so (the default
    // sensor's noise would make the bias correction over-correct near black).
    let noise_free = ["--read-noise-e", "0", "--full-well-e", "1e9"];
    // (method arguments, worst code error allowed; measured 0.29%, 0.56%, 0.31%, 1.8%)
    for (args, worst) in [
        (&noise_free[..], 0.01),
        (&[&noise_free[..], &["--lambda", "auto"]].concat()[..], 0.01),
        (&["--weights", "hat"][..], 0.01),
        (&["--method", "robertson"][..], 0.025),
    ] {
        let out = lightprobe(
            &[&["response", "--list", list, "--out", "r.csv"][..], args].concat(),
            d.path(),
        );
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let r = Response::read_csv(&d.path().join("r.csv")).unwrap();
        let e = worst_code(&r);
        assert!(e < worst, "{args:?}: worst code {e:.4} ≥ {worst}");
        // Noise-free frames: the data residual is the codes' rounding (measured 0.006–0.02 in ln).
        let residual = triple_after(&text, "residual (ln) ");
        assert!(
            residual.iter().all(|v| *v > 0.0 && *v < 0.03),
            "{args:?}: residual {residual:?}"
        );
        assert!(text.contains("scale: g(128) = 0"), "{text}");
        // The span is the written curve's, and near a gamma of 2.2's over codes
        // 1–254 (2.2 · log₂ 254 ≈ 17.6 stops; code 1 spans a factor of 11 in
        // exposure under rounding, so it is loosely determined: measured 17.0).
        let span = triple_after(&text, "span ");
        let want = 2.2 * (254.0f64).log2();
        for (c, s) in span.iter().enumerate() {
            let own = (r.log_exposure[c][254] - r.log_exposure[c][1]) / std::f64::consts::LN_2;
            assert!(
                (s - own).abs() < 0.01 && (s - want).abs() < 1.0,
                "{args:?}: span {s} vs {own:.2}, {want:.2}"
            );
        }
        let condition = triple_after(&text, "condition ");
        if args.contains(&"robertson") {
            assert!(text.contains("condition n/a"), "{text}");
        } else {
            assert!(
                condition.iter().all(|c| c.is_finite() && *c > 1.0),
                "{args:?}: {condition:?}"
            );
        }
        let plot = read_png(&d.path().join("r.png")).unwrap();
        assert!(plot.width >= 400 && plot.height >= 300);
        // A drawn curve: the plot is not one flat colour.
        assert!(plot.pixels.iter().any(|&v| v != plot.pixels[0]));
    }
    // Linear: the identity curve, no fit to report.
    let out = lightprobe(
        &["response", "--list", list, "--out", "lin.csv", "--method", "linear"],
        d.path(),
    );
    assert!(out.status.success());
    let r = Response::read_csv(&d.path().join("lin.csv")).unwrap();
    for z in [1usize, 10, 128, 255] {
        assert!(
            (r.log_exposure[1][z] - (z as f64 / 128.0).ln()).abs() < 1e-6,
            "code {z}"
        );
    }
    // A bad value names the option.
    let out = lightprobe(&["response", "--list", list, "--out", "x.csv", "--lambda=-3"], d.path());
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("lambda"));
    assert!(!d.path().join("x.csv").exists());
}

#[test]
fn gain_and_nd_enter_the_merge_as_effective_exposure_and_gain_as_noise() {
    // The same two effective exposures, 0.01 and 0.1 s, as plain times, and
    // as 0.04 s behind ND 0.25 and 0.025 s at gain 4: the frames are the same
    // codes, so the radiance must be the same; the ND frame's noise is the
    // plain frame's, the gain frame's is amplified.
    let l = ramp(3.0);
    let (plain, filtered) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let a = write_stack(plain.path(), &l, &[0.01, 0.1], 8, gamma);
    let frames = [(0.01, "0.04 nd=0.25".to_string()), (0.1, "0.025 gain=4".to_string())];
    // Each frame's estimate L_j = x(z_j) / Δt_j; a merge lies between them.
    let estimate = |z: usize, t: f64| 128.0 * true_response(8, |y| y.powf(2.2)).exposure(1, z as u16) / t;
    let b = write_stack_as(filtered.path(), &l, &frames, 8, gamma);
    let r = true_response(8, |y| y.powf(2.2));
    let csv = plain.path().join("true.csv");
    r.write_csv(&csv).unwrap();
    let merge = |list: &Path, dir: &Path| {
        let out = lightprobe(
            &[
                "merge",
                "--list",
                list.to_str().unwrap(),
                "--out",
                "m.exr",
                "--response",
                csv.to_str().unwrap(),
            ],
            dir,
        );
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        read_radiance_exr(&dir.join("m.exr")).unwrap()
    };
    let (ma, mb) = (merge(&a, plain.path()), merge(&b, filtered.path()));
    clean(&mb);
    let MergeWeighting::NoiseOptimal {
        full_well_e,
        read_noise_e,
    } = MergeOptions::default().weighting
    else {
        unreachable!()
    };
    // x = 128 e^g(z) is the linearised code; k electrons per unit of x.
    let x = |z: usize| 128.0 * r.exposure(1, z as u16);
    let k = full_well_e / x(255);
    let var_x = |z: usize, gain: f64| {
        let dx = (x(z + 1) - x(z - 1)) / 2.0;
        gain * x(z) / k + (gain * read_noise_e / k).powi(2) + dx * dx / 12.0
    };
    let (mut only_long, mut both) = (0, 0);
    for (i, &li) in l.iter().enumerate() {
        let (va, vb) = (ma.pixels[i][1] as f64, mb.pixels[i][1] as f64);
        assert_eq!((ma.valid[i], ma.flags[i]), (mb.valid[i], mb.flags[i]), "pixel {i}");
        let z_long = (gamma(li * 0.1) * 255.0).round() as usize;
        let z_short = (gamma(li * 0.01) * 255.0).round() as usize;
        if ma.valid[i] < 2 {
            // One frame or a bound: the same value whatever the weights.
            assert!((vb / va - 1.0).abs() < 1e-5, "pixel {i}: {vb} vs {va}");
        } else {
            // Two frames: different weights, each a convex combination.
            let (lo, hi) = (estimate(z_short, 0.01), estimate(z_long, 0.1));
            let (lo, hi) = (lo.min(hi) * (1.0 - 1e-5), lo.max(hi) * (1.0 + 1e-5));
            assert!(
                (lo..=hi).contains(&va) && (lo..=hi).contains(&vb),
                "pixel {i}: {va}, {vb} outside [{lo}, {hi}]"
            );
        }
        if ma.valid[i] == 1 && z_short <= 3 && (4..250).contains(&z_long) {
            // Only the long frame (gain 4 in b) counts: var L = var x / Δt².
            only_long += 1;
            let want_a = var_x(z_long, 1.0) / 0.01;
            let want_b = var_x(z_long, 4.0) / 0.01;
            let (got_a, got_b) = (ma.variance[i][1] as f64, mb.variance[i][1] as f64);
            assert!((got_a / want_a - 1.0).abs() < 1e-3, "pixel {i}: {got_a} vs {want_a}");
            assert!((got_b / want_b - 1.0).abs() < 1e-3, "pixel {i}: {got_b} vs {want_b}");
        } else if ma.valid[i] == 2 {
            both += 1;
            assert!(mb.variance[i][1] > ma.variance[i][1], "pixel {i}: gain adds noise");
            assert!((vb / va - 1.0).abs() < 0.05, "pixel {i}: {vb} vs {va}");
        }
    }
    assert!(
        only_long > 100 && both > 100,
        "{only_long} long-only and {both} two-frame pixels"
    );
}
