//! `run_capture` end to end on the simulator: folder layout, manifest, truth,
//! atomicity on failure.

use std::path::Path;

use lightprobe::capture::{open_camera, run_capture, CaptureOptions};
use lightprobe::manifest::{Manifest, Status};

use crate::common::{capture, small_config};

fn folders(out: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn capture_writes_six_stops_whose_exposures_match_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config("");
    let (s, truth) = capture(&cfg, dir.path()).unwrap();
    let m = Manifest::read(&s.dir.join("manifest.json")).unwrap();
    assert_eq!(m.status, Status::Complete);
    assert_eq!(m.frames.len(), s.manifest.frames.len());
    assert_eq!(m.frames[0].file, s.manifest.frames[0].file);
    let stops: std::collections::BTreeSet<usize> = m.frames.iter().map(|f| f.stop).collect();
    assert_eq!(stops.len(), 6);
    for f in &m.frames {
        assert!(s.dir.join(&f.file).is_file(), "{} missing", f.file);
        let t = truth.frame(f.seq).unwrap();
        assert!(
            (t.exposure.as_secs_f64() - f.exposure_s).abs() < 1e-12,
            "{}: manifest {} truth {:?}",
            f.file,
            f.exposure_s,
            t.exposure
        );
        assert_eq!(t.gain, f.gain);
        // The first stop is settled on its own (drain + 3 frames); the
        // others are written ahead, 2 queued + 3 latency frames early.
        assert!(f.settle_frames_skipped >= if f.stop == 0 { 3 } else { 5 }, "{f:?}");
    }
    // The long stops are stacks, recorded as such, with a warning each.
    let stacked: Vec<u32> = (3..6)
        .map(|s| m.frames.iter().filter(|f| f.stop == s).count() as u32)
        .collect();
    assert_eq!(stacked, vec![3, 5, 10]);
    assert_eq!(
        m.warnings.iter().filter(|w| w.contains("stacking")).count(),
        3,
        "{:?}",
        m.warnings
    );
    assert_eq!(m.f_number, 2.4);
    // The circle is detected in the merged radiance (nothing comes from the
    // simulator's truth), and lands within half a pixel of the true one.
    assert_eq!(m.probe.source, "detected");
    let [cx, cy, r] = m.probe.ball_circle.expect("the circle is recorded");
    let t = truth.ball;
    let off = ((cx - t.cx).powi(2) + (cy - t.cy).powi(2))
        .sqrt()
        .max((r - t.radius).abs());
    assert!(
        off < 0.5,
        "detected ({cx}, {cy}, {r}) vs true ({}, {}, {}): {off} px",
        t.cx,
        t.cy,
        t.radius
    );
    assert!(m.timing.physical_min_s > 3.5, "{:?}", m.timing);
    // The HDR outputs: the response (CSV + plot), the radiance map and, on
    // the simulator, its truth.
    for f in ["response.csv", "response.png", "radiance.exr", "truth.exr"] {
        assert!(s.dir.join(f).is_file(), "{f} missing");
    }
    let map = lightprobe::io::exr::read_radiance_exr(&s.dir.join("radiance.exr")).unwrap();
    assert_eq!((map.width, map.height), (320, 240));
    assert!(map.audit().is_none());
    assert_eq!(map.meta.exposures_s.len(), m.frames.len());
    // The probe and illumination outputs.
    for f in [
        "env.exr",
        "env_cube.exr",
        "env_reliability.exr",
        "sh.json",
        "lights.json",
        "diffuse.exr",
        "glossy_s10.exr",
    ] {
        assert!(s.dir.join(f).is_file(), "{f} missing");
    }
    // The unwrapped environment matches the simulator's sky (one scale per
    // channel: radiance is in camera units) where it is reliable and not a
    // clipped lower bound.
    let env = lightprobe::io::exr::read_latlong(&s.dir.join("env.exr")).unwrap();
    let rel = lightprobe::io::exr::read_latlong(&s.dir.join("env_reliability.exr")).unwrap();
    let sky = lightprobe::envmap::Environment::Procedural(lightprobe::envmap::ProceduralSky::default())
        .to_latlong(env.width, env.height, 2);
    let ds = |m: &lightprobe::envmap::LatLongMap| lightprobe::envmap::downsample(m, 16);
    let (e, t, r) = (ds(&env), ds(&sky), ds(&rel));
    let peak = t.peak();
    let mut ratios: Vec<(usize, f64)> = (0..e.pixels.len())
        .filter(|&k| r.pixels[k][0] > 0.6 && t.pixels[k][1] < 0.01 * peak && t.pixels[k][1] > 0.0)
        .map(|k| (k, e.pixels[k][1] as f64 / t.pixels[k][1] as f64))
        .collect();
    ratios.sort_by(|a, b| a.1.total_cmp(&b.1));
    let scale = ratios[ratios.len() / 2].1;
    let mut err: Vec<f64> = ratios.iter().map(|(_, q)| (q / scale - 1.0).abs()).collect();
    err.sort_by(f64::total_cmp);
    println!(
        "capture env.exr vs the sky (32×16, {} texels): median relative error {:.2}%",
        err.len(),
        err[err.len() / 2] * 100.0
    );
    assert!(
        err.len() > 100 && err[err.len() / 2] < 0.05,
        "median {}",
        err[err.len() / 2]
    );
    // Nothing but the finished folder is left behind.
    assert_eq!(
        folders(dir.path()),
        vec![s.dir.file_name().unwrap().to_string_lossy().into_owned()]
    );
}

#[test]
fn disconnect_mid_bracket_leaves_no_capture_looking_complete() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config("[sim.faults]\ndisconnect_after_frames = 25\n");
    let err = capture(&cfg, dir.path()).err().expect("must fail");
    assert!(err.to_string().contains("disconnected"), "{err}");
    let names = folders(dir.path());
    assert_eq!(names.len(), 1, "{names:?}");
    assert!(names[0].ends_with(".failed"), "{names:?}");
    let m = Manifest::read(&dir.path().join(&names[0]).join("manifest.json")).unwrap();
    assert_eq!(m.status, Status::Failed);
    assert!(m.error.unwrap().contains("disconnected"));
    assert!(m.frames.len() < 21);
}

#[test]
fn nd_stops_from_the_config_are_recorded_for_the_merge() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config("[bracket]\nstops = [\"1/200\"]\nnd_stops = [{ exposure = \"1/200\", od = 3.0 }]\n");
    let (s, truth) = capture(&cfg, dir.path()).unwrap();
    let nd: Vec<_> = s.manifest.frames.iter().filter(|f| f.nd_od == 3.0).collect();
    assert_eq!(nd.len(), 1);
    assert!((nd[0].nd_transmission - 1e-3).abs() < 1e-12);
    assert!((truth.frame(nd[0].seq).unwrap().transmission - 1e-3).abs() < 1e-12);
    assert_eq!(nd[0].clipped_fraction, 0.0);
}

#[test]
fn auto_capture_records_its_decisions() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config("[bracket.auto_limits]\nnd_od = 3.0\n");
    let opened = open_camera(&cfg).unwrap();
    let s = run_capture(
        &cfg,
        opened,
        dir.path(),
        CaptureOptions {
            auto: true,
            cancel: None,
            progress: &mut |_| {},
            label: None,
            position_m: None,
        },
    )
    .unwrap();
    let decisions = s.manifest.plan["decisions"].as_array().unwrap();
    assert!(
        decisions.iter().any(|d| d.as_str().unwrap().starts_with("metered")),
        "{decisions:?}"
    );
    assert!(s.manifest.frames.iter().any(|f| f.nd_od == 3.0));
}

#[test]
fn cancel_fails_the_capture_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config("");
    let cancel = std::sync::atomic::AtomicBool::new(true);
    let opened = open_camera(&cfg).unwrap();
    let err = run_capture(
        &cfg,
        opened,
        dir.path(),
        CaptureOptions {
            auto: false,
            cancel: Some(&cancel),
            progress: &mut |_| {},
            label: None,
            position_m: None,
        },
    )
    .err()
    .expect("cancelled");
    assert!(matches!(err, lightprobe::Error::Cancelled));
    assert!(folders(dir.path()).iter().all(|n| n.ends_with(".failed")));
}

#[test]
fn capture_measures_the_balls_reflectance_from_the_background() {
    let dir = tempfile::tempdir().unwrap();
    // A wide lens (90° across): background directions far enough off the
    // ball are reflected inside the rim band. 4×4 samples a pixel: the rim
    // band is a few pixels wide at 640×480, and the default 2×2 aliases it
    // (measured: −2.1/−2.2/−3.0% at 2×2, −1.0/−1.2/−1.2% at 4×4,
    // −0.2/−0.4/−1.1% at 2×2 and 1280×960), as a sensor that integrates
    // its pixels' area does not.
    let cfg = small_config("[sim.ball]\nreflectance = [0.6, 0.65, 0.7]\n[sim]\nwidth = 640\nheight = 480\nantialias = 4\n[sim.lens]\nfx = 320.0\nfy = 320.0\n[probe]\nmeasure_reflectance = true\n");
    let (s, _) = capture(&cfg, dir.path()).unwrap();
    let m = Manifest::read(&s.dir.join("manifest.json")).unwrap();
    assert_eq!(m.probe.reflectance_source.as_deref(), Some("measured"));
    let rho = m.probe.reflectance.unwrap();
    println!("measured reflectance from the merged capture: {rho:?} (truth [0.6, 0.65, 0.7])");
    for (got, want) in rho.iter().zip([0.6, 0.65, 0.7]) {
        assert!((got / want - 1.0).abs() < 0.03, "{rho:?}");
    }
}

#[cfg(feature = "gpu")]
#[test]
fn capture_writes_a_preview_that_matches_its_best_frame_with_an_object_added() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = capture(&small_config(""), dir.path()).unwrap();
    let m = Manifest::read(&s.dir.join("manifest.json")).unwrap();
    assert!(!m.warnings.iter().any(|w| w.contains("preview")), "{:?}", m.warnings);
    let preview = lightprobe::io::png::read_png(&s.dir.join("preview.png")).unwrap();
    let best = m.best_exposed_frame().unwrap();
    let frame = lightprobe::io::png::read_png(&s.dir.join(&best.file)).unwrap();
    assert_eq!((preview.width, preview.height), (frame.width, frame.height));
    // The video re-encoded through the recovered response and the frame's
    // exposure gives the frame back (no double gamma) away from the object.
    let w = frame.width as usize;
    let diff: Vec<(usize, i32, bool)> = preview
        .pixels
        .chunks_exact(3)
        .zip(frame.pixels.chunks_exact(3))
        .enumerate()
        .map(|(k, (p, f))| {
            let d = p
                .iter()
                .zip(f)
                .map(|(a, b)| (*a as i32 - *b as i32).abs())
                .max()
                .unwrap();
            // Clipped or black in the frame: the merge holds a bound there.
            (k % w, d, f.iter().all(|v| *v < 250 && *v > 3))
        })
        .collect();
    let changed: Vec<usize> = diff.iter().filter(|d| d.1 > 20).map(|d| d.0).collect();
    let object_x = changed.iter().sum::<usize>() as f64 / changed.len().max(1) as f64;
    let away: Vec<i32> = diff
        .iter()
        .filter(|d| d.2 && (d.0 as f64 - object_x).abs() > 90.0)
        .map(|d| d.1)
        .collect();
    let (same, total, changed) = (away.iter().filter(|d| **d <= 3).count(), away.len(), changed.len());
    println!(
        "preview: {same} of {total} unclipped pixels away from the object within 3 codes of the frame; \
         {changed} changed by the object (centred at x = {object_x:.0})"
    );
    assert!(total > 10_000 && same as f64 > 0.97 * total as f64, "{same} of {total}");
    assert!(changed > 500, "the object must show: {changed} pixels changed");
    // `lightprobe render` on the same folder: the bunny, three frames, a report.
    let out = dir.path().join("bunny.png");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(["render", "--capture"])
        .arg(&s.dir)
        .arg("--mesh")
        .arg(crate::common::test_data("valid/meshes/bunny.obj"))
        .args(["--frames", "3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}{}", String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("3 frames") && text.contains("69666 triangles"), "{text}");
    let bunny = lightprobe::io::png::read_png(&out).unwrap();
    let differs = bunny.pixels.iter().zip(&preview.pixels).filter(|(a, b)| a != b).count();
    assert!(differs > 1000, "{differs}");
    println!("{text}");
    // Stereo through the HMD profile, with a second probe 0.5 m along +x
    // and the object moving there: the nearest probe changes on the way.
    let second = dir.path().join("probe-b");
    std::fs::create_dir_all(&second).unwrap();
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s.dir.join("manifest.json")).unwrap()).unwrap();
    let x = m["probe"]["position_m"][0].as_f64().unwrap();
    m["probe"]["position_m"][0] = serde_json::json!(x + 0.5);
    std::fs::write(second.join("manifest.json"), m.to_string()).unwrap();
    std::fs::copy(s.dir.join("diffuse.exr"), second.join("diffuse.exr")).unwrap();
    let out = dir.path().join("stereo.png");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args([
            "render",
            "--hmd",
            "sim",
            "--shadows",
            "on",
            "--probe-mode",
            "nearest",
            "--capture",
        ])
        .arg(&s.dir)
        .arg("--probe")
        .arg(&second)
        .args(["--move", "0.6,0,0", "--frames", "3", "--samples", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}{}", String::from_utf8_lossy(&o.stderr));
    println!("{text}");
    assert!(
        text.contains("latency") && text.contains("lens pre-distortion"),
        "{text}"
    );
    assert!(text.contains("from frame 0: capture-"), "{text}");
    assert!(
        text.contains("from frame 1: probe-b") || text.contains("from frame 2: probe-b"),
        "{text}"
    );
    let stereo = lightprobe::io::png::read_png(&out).unwrap();
    assert_eq!((stereo.width, stereo.height), (2560, 720));
    // Posed in the probe frame: standing 12 cm to the ball's +x.
    let at = format!(
        "{},{},{}",
        x + 0.12,
        m["probe"]["position_m"][1].as_f64().unwrap(),
        m["probe"]["position_m"][2].as_f64().unwrap()
    );
    let posed = dir.path().join("posed.png");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(["render", "--at", &at, "--capture"])
        .arg(&s.dir)
        .arg("--out")
        .arg(&posed)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let posed = lightprobe::io::png::read_png(&posed).unwrap();
    let moved = posed.pixels.iter().zip(&preview.pixels).filter(|(a, b)| a != b).count();
    assert!(moved > 500, "{moved}");
    // The glossy map read from the dual paraboloid looks like the lat-long.
    let glossy = |format: &str| {
        let out = dir.path().join(format!("glossy-{format}.png"));
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_lightprobe"))
            .args(["render", "--specular", "0.5", "--glossy-format", format, "--capture"])
            .arg(&s.dir)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        lightprobe::io::png::read_png(&out).unwrap().pixels
    };
    let (ll, para) = (glossy("latlong"), glossy("paraboloid"));
    let off = ll.iter().zip(&para).filter(|(a, b)| a.abs_diff(**b) > 3).count();
    println!(
        "glossy: {off} of {} channel values differ by more than 3 codes",
        ll.len()
    );
    assert!(off * 200 < ll.len(), "{off}");
    // The pipeline's feed: a watched captures folder sends each capture
    // that completes there, and nothing else.
    let watched = dir.path().join("watched");
    let plant = |name: &str, status: &str| {
        let d = watched.join(name);
        std::fs::create_dir_all(&d).unwrap();
        let mut m = m.clone();
        m["status"] = serde_json::json!(status);
        std::fs::write(d.join("manifest.json"), m.to_string()).unwrap();
        std::fs::copy(s.dir.join("diffuse.exr"), d.join("diffuse.exr")).unwrap();
    };
    plant("capture-a", "complete");
    let rx = lightprobe::render::live::watch(watched.clone(), None, std::time::Duration::from_millis(20), false);
    plant(".staging-capture-b", "complete");
    plant("capture-c.failed", "failed");
    plant("capture-d", "complete");
    let got = rx
        .recv_timeout(std::time::Duration::from_secs(10))
        .expect("the new capture");
    assert_eq!(got.name, "capture-d");
    assert!(
        rx.recv_timeout(std::time::Duration::from_millis(300)).is_err(),
        "only capture-d"
    );
    // `view`: the same frames in a window, on a virtual X server (xvfb,
    // installed by tools/setup), in stereo.
    let o = std::process::Command::new("xvfb-run")
        .args([
            "-a",
            env!("CARGO_BIN_EXE_lightprobe"),
            "view",
            "--hmd",
            "sim",
            "--frames",
            "3",
            "--capture",
        ])
        .arg(&s.dir)
        .output()
        .expect("xvfb-run (tools/setup installs xvfb)");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        text.contains("3 frames of 2560×720") && text.contains("→ present"),
        "{text}"
    );
    println!("{text}");
    // Without a display, a clear error.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(["view", "--frames", "1", "--capture"])
        .arg(&s.dir)
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("xvfb-run"), "{err}");
    // A broken mesh is a clear error.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(["render", "--capture"])
        .arg(&s.dir)
        .arg("--mesh")
        .arg(crate::common::test_data(
            "invalid/meshes/IndexOutOfRange/IndexOutOfRange.gltf",
        ))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("IndexOutOfRange.gltf"), "{err}");
}

#[test]
fn the_capture_writes_radiance_exr_with_the_configured_compression() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config("[output]\nexr_compression = \"rle\"\n[bracket]\nstops = [\"1/200\", \"1/30\", \"1/2\"]\n");
    let (s, _) = capture(&cfg, dir.path()).unwrap();
    let meta = exr::meta::MetaData::read_from_file(s.dir.join("radiance.exr"), false).unwrap();
    assert_eq!(meta.headers[0].compression, exr::compression::Compression::RLE);
    let map = lightprobe::io::exr::read_radiance_exr(&s.dir.join("radiance.exr")).unwrap();
    assert!(map.audit().is_none());
    // A compression the writer does not offer is a config error naming the choices.
    let text = crate::common::small_config_text("[output]\nexr_compression = \"dwaa\"\n");
    let e = lightprobe::config::Config::parse(&text, std::path::Path::new("bad.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.toml") && e.contains("dwaa") && e.contains("piz"), "{e}");
}
