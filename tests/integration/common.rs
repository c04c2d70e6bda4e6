//! Helpers shared by the integration tests.

use lightprobe::camera::sim::{SimCamera, SimParams};
use lightprobe::capture::{open_camera, run_capture, CaptureOptions};
use lightprobe::config::Config;
use lightprobe::envmap::{Environment, ProceduralSky};
use std::path::Path;

/// A small, fast simulated webcam (320×240, same field of view as the default).
pub fn small_params() -> SimParams {
    let mut p = SimParams {
        width: 320,
        height: 240,
        ..SimParams::default()
    };
    p.lens.fx = 275.0;
    p.lens.fy = 275.0;
    p
}

/// The built-in sky.
pub fn sky() -> Environment {
    Environment::Procedural(ProceduralSky::default())
}

/// A small simulated camera.
pub fn small_camera(f: impl FnOnce(&mut SimParams)) -> SimCamera {
    let mut p = small_params();
    f(&mut p);
    SimCamera::new(p, &sky()).expect("valid sim params")
}

/// The default config with the small simulator, with `extra` TOML merged
/// over it (tables merge key by key).
pub fn small_config(extra: &str) -> Config {
    let text = small_config_text(extra);
    Config::parse(&text, std::path::Path::new("test-config.toml")).expect("test config is valid")
}

/// The TOML of [`small_config`]. Its `probe.intrinsics` (unless `extra`
/// gives them) are the nominal `[sim.lens]`: the small test rig's camera is
/// taken as perfectly calibrated, since configs/sim.toml's measured
/// intrinsics are for its 1280×960 camera.
pub fn small_config_text(extra: &str) -> String {
    let mut base: toml::Table = include_str!("../../configs/sim.toml").parse().expect("sim.toml parses");
    let small: toml::Table = "[sim]\nwidth = 320\nheight = 240\n[sim.lens]\nfx = 275.0\nfy = 275.0\n"
        .parse()
        .unwrap();
    merge(&mut base, small);
    let probe = base
        .get_mut("probe")
        .and_then(|p| p.as_table_mut())
        .expect("sim.toml has [probe]");
    probe.remove("intrinsics");
    let extra: toml::Table = extra.parse().expect("test TOML parses");
    let own_intrinsics = extra
        .get("probe")
        .and_then(|p| p.as_table())
        .is_some_and(|p| p.contains_key("intrinsics") || p.contains_key("camera"));
    merge(&mut base, extra);
    if own_intrinsics {
        return toml::to_string(&base).expect("serialises");
    }
    let sim: lightprobe::camera::sim::SimParams = base
        .get("sim")
        .cloned()
        .expect("sim.toml has [sim]")
        .try_into()
        .expect("the test's [sim] parses");
    let lens = sim.camera_model();
    let probe = base
        .get_mut("probe")
        .and_then(|p| p.as_table_mut())
        .expect("sim.toml has [probe]");
    probe.insert(
        "intrinsics".into(),
        toml::Value::try_from(&lens).expect("a camera model serialises"),
    );
    toml::to_string(&base).expect("serialises")
}

fn merge(into: &mut toml::Table, from: toml::Table) {
    for (k, v) in from {
        match (into.get_mut(&k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
            (_, v) => {
                into.insert(k, v);
            }
        }
    }
}

/// A file of the repository's own test data (`tests/data/`, provenance in
/// its README); panics with the path if it is absent.
pub fn test_data(rel: &str) -> std::path::PathBuf {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel);
    assert!(
        p.exists(),
        "test data missing: {} (see tests/data/README.md)",
        p.display()
    );
    p
}

/// Opens the configured (simulated) camera and runs one fixed-plan capture
/// into `out`; returns the summary and the simulator's truth.
pub fn capture(
    cfg: &Config,
    out: &Path,
) -> Result<(lightprobe::capture::CaptureSummary, lightprobe::camera::sim::SimTruth), lightprobe::Error> {
    let opened = open_camera(cfg)?;
    let truth = opened.truth.clone().expect("simulated");
    let s = run_capture(
        cfg,
        opened,
        out,
        CaptureOptions {
            auto: false,
            cancel: None,
            progress: &mut |_| {},
            label: None,
            position_m: None,
        },
    )?;
    Ok((s, truth))
}

/// A `w × h` lat-long map of grey radiance f(direction) at texel centres.
pub fn latlong_of(w: u32, h: u32, f: impl Fn(glam::DVec3) -> f32) -> lightprobe::envmap::LatLongMap {
    use lightprobe::envmap::{latlong_uv_to_dir, texel_center_uv};
    lightprobe::envmap::LatLongMap::new(
        w,
        h,
        (0..w * h)
            .map(|k| {
                let (u, v) = texel_center_uv(k % w, k / w, w, h);
                [f(latlong_uv_to_dir(u, v)); 3]
            })
            .collect(),
    )
}

/// Every file under `dir`, recursively, sorted (none if `dir` is absent).
pub fn files_under(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for p in entries.filter_map(|e| e.ok()).map(|e| e.path()) {
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// Writes synthetic frame `j` (RGB samples, `bits` significant bits) as
/// `fJ.png` in `dir`; returns the file name, for the exposure list.
pub fn write_synthetic_frame(
    dir: &std::path::Path,
    j: usize,
    (width, height): (u32, u32),
    bits: u8,
    pixels: Vec<u16>,
) -> String {
    let f = lightprobe::image::Frame {
        seq: j as u64,
        timestamp: std::time::Duration::ZERO,
        width,
        height,
        bit_depth: bits,
        pixels,
        reported: None,
    };
    let name = format!("f{j}.png");
    lightprobe::io::png::write_frame_png(&dir.join(&name), &f).unwrap();
    name
}
