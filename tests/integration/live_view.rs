//! `lightprobe view --live`: the live loop of `render --live` in a window,
//! the real binary on a virtual X server (`xvfb-run`, installed by
//! tools/setup), on the simulated stereo HMD (configs/hmd-sim.toml) and a
//! small simulated capture's illumination.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{capture, small_config};

/// A small simulated capture to light the objects, in `dir`.
fn lighting(dir: &Path) -> PathBuf {
    capture(&small_config(""), dir).unwrap().0.dir
}

/// configs/hmd-sim.toml with its files made absolute and `extra` appended,
/// written into `dir`.
fn profile(dir: &Path, extra: &str) -> PathBuf {
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let text = std::fs::read_to_string(configs.join("hmd-sim.toml")).unwrap();
    let abs = configs.display().to_string();
    let text = text
        .replace("scene = \"sim.toml\"", &format!("scene = \"{abs}/sim.toml\""))
        .replace("\"hmd-sim/", &format!("\"{abs}/hmd-sim/"));
    let p = dir.join("hmd.toml");
    std::fs::write(&p, text + extra).unwrap();
    p
}

/// `xvfb-run -a lightprobe view --live ARGS`: stdout and the JSON report.
fn view_live(dir: &Path, args: &[&str]) -> (String, serde_json::Value) {
    let report = dir.join("view.json");
    let o = Command::new("xvfb-run")
        .args(["-a", env!("CARGO_BIN_EXE_lightprobe"), "view", "--live"])
        .args(args)
        .arg("--report")
        .arg(&report)
        .output()
        .expect("xvfb-run (tools/setup installs xvfb)");
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{text}{}", String::from_utf8_lossy(&o.stderr));
    println!("{text}");
    let json = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    (text, json)
}

#[test]
fn view_live_presents_five_frames_of_the_simulated_hmd_in_a_window() {
    let dir = tempfile::tempdir().unwrap();
    let cap = lighting(dir.path());
    let config = profile(dir.path(), "");
    let (text, r) = view_live(
        dir.path(),
        &[
            "--frames",
            "5",
            "--config",
            config.to_str().unwrap(),
            "--capture",
            cap.to_str().unwrap(),
        ],
    );
    assert!(text.contains("5 frames from simulated stereo HMD"), "{text}");
    assert!(
        text.contains("window: 5 frames presented (0 marked stale), 640×240; latency capture → present p50"),
        "{text}"
    );
    // The loop's report and the window's: capture → present is after the
    // loop's capture → read-back, frame by frame.
    assert_eq!(r["frames"], 5);
    assert_eq!(r["window"]["shown"], 5);
    let per = r["window"]["per_frame_present_latency_ms"].as_array().unwrap();
    let frames = r["per_frame"].as_array().unwrap();
    assert_eq!(per.len(), 5);
    for (w, f) in per.iter().zip(frames) {
        let (w, f) = (w.as_f64().unwrap(), f["latency_ms"].as_f64().unwrap());
        assert!(w >= f && w < f + 5000.0, "window {w} ms, loop {f} ms");
    }
    assert!(r["window"]["present_latency_ms"]["max"].as_f64().unwrap() > 0.0);
}

#[test]
fn view_live_marks_a_stall_and_a_disconnect_stale_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let cap = lighting(dir.path());
    // Frames 3–39 never come (on the virtual clock: 3 timeouts of 200 ms
    // before frame 40 is ready), then frames 45 and 46's slots are gone.
    let config = profile(dir.path(), "\n[sim.faults]\nstall = [3, 40]\ndisconnect = [45, 47]\n");
    let (text, r) = view_live(
        dir.path(),
        &[
            "--frames",
            "14",
            "--virtual-clock",
            "--config",
            config.to_str().unwrap(),
            "--capture",
            cap.to_str().unwrap(),
        ],
    );
    let stale: Vec<bool> = r["per_frame"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["stale"].as_bool().unwrap())
        .collect();
    let want: Vec<bool> = (0..14).map(|k| matches!(k, 3..=5 | 11..=12)).collect();
    assert_eq!(stale, want, "{text}");
    assert_eq!(r["window"]["marked_stale"], 5, "{text}");
    let messages: Vec<&str> = r["messages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap())
        .collect();
    assert!(
        messages.iter().any(|m| m.starts_with("frame 3: no video")),
        "{messages:?}"
    );
    assert!(
        messages.iter().any(|m| m.starts_with("frame 6: video back")),
        "{messages:?}"
    );
    assert!(
        messages
            .iter()
            .any(|m| m.starts_with("frame 11:") && m.contains("disconnected")),
        "{messages:?}"
    );
    assert!(text.contains("window: 14 frames presented (5 marked stale)"), "{text}");
}

#[test]
fn a_bad_fault_range_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let config = profile(dir.path(), "\n[sim.faults]\nstall = [5, 5]\n");
    let o = Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(["render", "--live", "--frames", "1", "--capture", "none", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("sim.faults.stall"), "{err}");
}

/// `bench live --soak`: the loop's resident memory is flat once warm. Until
/// the shadow pass and the simulated HMD's pass read their loop bounds
/// from storage buffers, lavapipe compiled both again every frame and kept
/// every compile (about 3.4 MiB a frame at 2×320×240 with one shadow light:
/// some 270 MiB between this soak's first and last samples).
#[test]
fn a_soak_of_the_live_loop_keeps_its_memory_flat() {
    let dir = tempfile::tempdir().unwrap();
    let p = profile(dir.path(), "");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replace("max_samples = 4", "max_samples = 1")
        .replace("max_shadow_lights = 4", "max_shadow_lights = 1");
    assert!(
        text.contains("max_shadow_lights = 1"),
        "the profile's [live] keys moved"
    );
    std::fs::write(&p, text).unwrap();
    let out = dir.path().join("soak");
    let run = Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args([
            "bench",
            "live",
            "--soak",
            "100",
            "--every",
            "10",
            "--warmup",
            "40",
            "--no-tracking",
        ])
        .arg("--config")
        .arg(&p)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let s: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("soak.json")).unwrap()).unwrap();
    assert_eq!(
        s["config"],
        serde_json::json!([1, 1]),
        "one sample, one shadow light: {s}"
    );
    let (first, last) = (s["rss"]["first"].as_f64().unwrap(), s["rss"]["last"].as_f64().unwrap());
    assert!(first > 50.0, "RSS was read: {first} MiB");
    assert!(
        last - first < 30.0,
        "RSS grew from {first:.1} to {last:.1} MiB over 100 frames"
    );
}
