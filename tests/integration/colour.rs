//! Shared radiance units: the probe camera and the HMD camera photograph
//! the same chart; the fitted transfer matches the simulator's truth.

use lightprobe::camera::sim::sensor::SensorParams;
use lightprobe::envmap::LatLongMap;
use lightprobe::render::colour::{read_patches, ColourTransfer};

/// Linear DN per second per unit radiance of a simulated sensor, channel c:
/// electrons per second × DN per electron (the sim's truth for the units of
/// its `radiance.exr`).
fn rate(s: &SensorParams, c: usize) -> f64 {
    s.mean_electrons(1.0, c, 1.0, 1.0) * s.max_code() as f64 / s.adc_full_scale_e()
}

/// A deterministic chart: 24 patches of assorted linear RGB reflectance.
fn chart() -> Vec<[f64; 3]> {
    let mut x = 12345u64;
    let mut next = || {
        x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        0.03 + 0.9 * ((x >> 33) as f64 / (1u64 << 31) as f64)
    };
    (0..24).map(|_| [next(), next(), next()]).collect()
}

/// The two cameras' readings of `patches` under light `l`, with 0.2%
/// multiplicative noise (a few hundred frames' mean), through `hmd_mix`
/// (a crosstalk between the HMD camera's channels; identity for none).
type Rgb = [f64; 3];

fn photograph(patches: &[Rgb], hmd_mix: [Rgb; 3]) -> (Vec<Rgb>, Vec<Rgb>, [Rgb; 3]) {
    let probe = SensorParams::default();
    let hmd = SensorParams {
        sensitivity_e: [30_000.0, 61_000.0, 52_000.0],
        f_number: 2.0,
        ..SensorParams::default()
    };
    let l = [1.0, 0.9, 0.75];
    let mut k = 0u32;
    let mut noise = || {
        k += 1;
        1.0 + 0.002 * ((k as f64 * 12.9898).sin() * 43_758.547).fract()
    };
    let mut truth = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            truth[i][j] = hmd_mix[i][j] * rate(&hmd, j) / rate(&probe, j);
        }
    }
    let (mut p, mut h) = (Vec::new(), Vec::new());
    for r in patches {
        let radiance: [f64; 3] = std::array::from_fn(|c| r[c] * l[c]);
        p.push(std::array::from_fn(|c| radiance[c] * rate(&probe, c) * noise()));
        h.push(std::array::from_fn(|i| {
            (0..3).map(|j| hmd_mix[i][j] * radiance[j] * rate(&hmd, j)).sum::<f64>() * noise()
        }));
    }
    (p, h, truth)
}

fn worst_error(fit: &ColourTransfer, truth: &[[f64; 3]; 3]) -> f64 {
    let scale = truth
        .iter()
        .map(|r| r.iter().cloned().fold(0.0, f64::max))
        .fold(0.0, f64::max);
    (0..9)
        .map(|k| (fit.matrix[k / 3][k % 3] - truth[k / 3][k % 3]).abs() / scale)
        .fold(0.0, f64::max)
}

const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

#[test]
fn a_colour_chart_recovers_the_simulated_cameras_transfer() {
    for (what, mix) in [
        ("two sensors", IDENTITY),
        (
            "with crosstalk",
            [[0.9, 0.08, 0.02], [0.05, 0.9, 0.05], [0.01, 0.1, 0.89]],
        ),
    ] {
        let (p, h, truth) = photograph(&chart(), mix);
        let fit = ColourTransfer::fit(&p, &h).unwrap();
        let err = worst_error(&fit, &truth);
        println!(
            "{what}: {} fit, scale {:.4}, worst matrix error {:.3}% of its largest entry, residual {:.3}%",
            fit.model,
            fit.scale,
            100.0 * err,
            100.0 * fit.rms_relative
        );
        assert_eq!(fit.model, "full");
        assert!(err < 0.005, "{what}: {err}");
        // The scale is the luminance gain of M.
        let y = |v: [f64; 3]| 0.2126 * v[0] + 0.7152 * v[1] + 0.0722 * v[2];
        assert!((fit.scale - y(fit.apply([1.0; 3]))).abs() < 1e-12);
    }
}

#[test]
fn a_grey_card_fits_per_channel_gains_and_maps_carry_over() {
    let greys: Vec<[f64; 3]> = [0.05, 0.18, 0.4, 0.9].iter().map(|&g| [g; 3]).collect();
    let (p, h, truth) = photograph(&greys, IDENTITY);
    let fit = ColourTransfer::fit(&p, &h).unwrap();
    assert_eq!(fit.model, "diagonal");
    assert!(worst_error(&fit, &truth) < 0.005, "{:?} vs {truth:?}", fit.matrix);
    // A map in probe units carried into the HMD's.
    let map = LatLongMap::new(4, 2, vec![[1.0, 2.0, 3.0]; 8]);
    let out = fit.apply_map(&map);
    let want = fit.apply([1.0, 2.0, 3.0]);
    assert!(out
        .pixels
        .iter()
        .all(|v| (0..3).all(|c| (v[c] as f64 - want[c]).abs() < 1e-4 * want[c])));
    // Round trip through JSON.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("transfer.json");
    fit.write(&path).unwrap();
    let back = ColourTransfer::read(&path).unwrap();
    assert_eq!(back.model, fit.model);
    assert!((0..9).all(|k| (back.matrix[k / 3][k % 3] - fit.matrix[k / 3][k % 3]).abs() < 1e-12));
}

#[test]
fn bad_patches_are_clear_errors() {
    assert!(ColourTransfer::fit(&[[1.0; 3]], &[]).is_err());
    assert!(ColourTransfer::fit(&[[f64::NAN, 1.0, 1.0]], &[[1.0; 3]]).is_err());
    assert!(ColourTransfer::fit(&[[0.0; 3]], &[[0.0; 3]]).is_err(), "all black");
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("p.csv");
    std::fs::write(&csv, "r,g,b\n0.1,0.2,0.3\n0.4,0.5\n").unwrap();
    let err = read_patches(&csv).unwrap_err().to_string();
    assert!(err.contains("line 3"), "{err}");
    std::fs::write(&csv, "r,g,b\n0.1,0.2,0.3\n").unwrap();
    assert_eq!(read_patches(&csv).unwrap(), vec![[0.1, 0.2, 0.3]]);
}

#[test]
fn the_colour_command_fits_from_csv_and_names_a_bad_file() {
    let dir = tempfile::tempdir().unwrap();
    let (p, h, truth) = photograph(&chart(), IDENTITY);
    let csv = |name: &str, v: &[[f64; 3]]| {
        let path = dir.path().join(name);
        let rows: Vec<String> = v.iter().map(|r| format!("{},{},{}", r[0], r[1], r[2])).collect();
        std::fs::write(&path, format!("r,g,b\n{}\n", rows.join("\n"))).unwrap();
        path
    };
    let (pp, hp) = (csv("probe.csv", &p), csv("hmd.csv", &h));
    let out = dir.path().join("colour.json");
    let colour = || {
        std::process::Command::new(env!("CARGO_BIN_EXE_lightprobe"))
            .arg("colour")
            .arg("--probe")
            .arg(&pp)
            .arg("--hmd")
            .arg(&hp)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let o = colour();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(worst_error(&ColourTransfer::read(&out).unwrap(), &truth) < 0.005);
    std::fs::write(&hp, "r,g,b\n1,2\n").unwrap();
    let o = colour();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("hmd.csv") && err.contains("line 2"),
        "{err}"
    );
}
