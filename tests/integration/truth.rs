//! The simulator's truth is for scoring only: nothing the pipeline writes
//! depends on it, and what it writes is scored against it.

use std::collections::BTreeMap;
use std::path::Path;

use lightprobe::manifest::Manifest;

use crate::common::{capture, small_config};

/// Every file under `dir` (relative path → bytes).
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    crate::common::files_under(dir)
        .into_iter()
        .map(|p| {
            (
                p.strip_prefix(dir).unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect()
}

/// A manifest without what differs between two runs of the same capture:
/// the wall-clock fields.
fn timeless(m: &Path) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::to_value(Manifest::read(m).unwrap()).unwrap();
    for key in ["created_utc", "timing"] {
        v.as_object_mut().unwrap().remove(key);
    }
    for f in v["frames"].as_array_mut().unwrap() {
        f.as_object_mut()
            .unwrap()
            .retain(|k, _| !k.contains("time") && !k.ends_with("_at"));
    }
    v
}

#[test]
fn without_truth_writing_every_other_output_is_the_same() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let bracket = "[bracket]\nstops = [\"1/200\", \"1/30\", \"1/2\"]\n";
    let (with, _) = capture(&small_config(bracket), a.path()).unwrap();
    let (without, _) = capture(
        &small_config(&format!("{bracket}[output]\nwrite_truth = false\n")),
        b.path(),
    )
    .unwrap();
    let (fa, fb) = (files(&with.dir), files(&without.dir));
    let truth_files: Vec<&String> = fa.keys().filter(|k| !fb.contains_key(*k)).collect();
    assert_eq!(
        truth_files,
        ["truth.exr", "truth.json"],
        "only the truth files are missing"
    );
    assert!(fb.keys().all(|k| fa.contains_key(k)), "nothing new without the truth");
    assert!(fa.len() > 10, "a full capture: {:?}", fa.keys());
    for (name, bytes) in &fb {
        match name.rsplit('.').next() {
            Some("json") if name == "manifest.json" => {
                assert_eq!(timeless(&with.dir.join(name)), timeless(&without.dir.join(name)));
            }
            // The EXR writer stores its header attributes in hash order:
            // compare what the files hold.
            Some("exr") => {
                let read = |d: &Path| exr::prelude::read_all_flat_layers_from_file(d.join(name)).unwrap();
                assert!(read(&with.dir) == read(&without.dir), "{name} differs");
            }
            _ => assert!(bytes == &fa[name], "{name} differs"),
        }
    }
}

#[test]
fn the_default_configs_intrinsics_are_its_calibration_and_near_the_true_lens() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cfg = lightprobe::config::Config::load(&root.join("configs/sim.toml")).unwrap();
    let given = cfg
        .probe
        .intrinsics
        .clone()
        .expect("configs/sim.toml gives the intrinsics");
    let yml = lightprobe::calib::output::read_camera_yml(&root.join("configs/sim-camera.yml")).unwrap();
    assert_eq!(
        given, yml,
        "configs/sim.toml's [probe.intrinsics] are configs/sim-camera.yml's"
    );
    // Scored against the simulator's lens: within 3σ of the calibration's
    // own uncertainty (1σ fx 0.38, fy 0.37, cx 0.21, cy 0.25 px).
    let truth = cfg.sim.camera_model();
    for (what, got, want, sigma) in [
        ("fx", given.fx, truth.fx, 0.38),
        ("fy", given.fy, truth.fy, 0.37),
        ("cx", given.cx, truth.cx, 0.21),
        ("cy", given.cy, truth.cy, 0.25),
    ] {
        assert!((got - want).abs() < 3.0 * sigma, "{what} {got} vs true {want}");
    }
    assert_eq!((given.width, given.height), (truth.width, truth.height));
}
