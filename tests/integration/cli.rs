//! The `lightprobe` binary: the Quick start job, exit codes, error messages.

use std::process::Command;

fn lightprobe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lightprobe"))
}

#[test]
fn quick_start_capture_on_the_default_simulator() {
    let dir = tempfile::tempdir().unwrap();
    let out = lightprobe()
        .args(["capture", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("21 frames in 6 stops"), "{stdout}");
    // Its log goes to a pipe here, so it carries no colour codes (a journal
    // or a log file shows them as garbage), but it does carry the warnings.
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("WARN"), "{stderr}");
    assert!(!stderr.contains('\u{1b}'), "colour codes in a piped log: {stderr:?}");
    let folder = std::fs::read_dir(dir.path()).unwrap().next().unwrap().unwrap().path();
    let m = lightprobe::manifest::Manifest::read(&folder.join("manifest.json")).unwrap();
    let per_stop: Vec<f64> = (0..6)
        .map(|s| m.frames.iter().filter(|f| f.stop == s).map(|f| f.exposure_s).sum())
        .collect();
    for (got, want) in per_stop
        .iter()
        .zip([1.0 / 200.0, 1.0 / 100.0, 1.0 / 30.0, 0.5, 1.0, 2.0])
    {
        assert!((got - want).abs() / want < 0.01, "stop total {got} vs {want}");
    }
}

#[test]
fn bad_config_names_the_key_and_exits_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[bracket]\nstops = [\"1/200\"]\nframes_per_stpo = 2\n").unwrap();
    let out = lightprobe()
        .args(["capture", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.path().join("o"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("frames_per_stpo") && err.contains("bad.toml"), "{err}");
    assert_eq!(err.lines().filter(|l| l.starts_with("error:")).count(), 1, "{err}");
    assert!(!dir.path().join("o").exists(), "nothing written for a bad config");

    std::fs::write(&cfg, "[sim.sensor]\nfull_well_e = -5\n").unwrap();
    let out = lightprobe().args(["capture", "--config"]).arg(&cfg).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("sim.sensor.full_well_e"));

    let out = lightprobe()
        .args(["capture", "--config", "/nonexistent/x.toml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.toml"));
}

#[test]
fn measure_latency_writes_the_profile() {
    let dir = tempfile::tempdir().unwrap();
    let profile = dir.path().join("profile.toml");
    let cfg = dir.path().join("c.toml");
    std::fs::write(
        &cfg,
        "[sim]\nwidth = 320\nheight = 240\nlatency_frames = 4\n[sim.lens]\nfx = 275.0\nfy = 275.0\n",
    )
    .unwrap();
    let out = lightprobe()
        .args(["measure-latency", "--trials", "3", "--config"])
        .arg(&cfg)
        .arg("--write-profile")
        .arg(&profile)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let p: lightprobe::config::CameraProfile = toml::from_str(&std::fs::read_to_string(&profile).unwrap()).unwrap();
    assert_eq!(p.settle_frames, 4);
    assert!(p.settle_measured);
}
