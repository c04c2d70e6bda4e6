//! The V4L2 path through the real `uvcvideo` driver: the camera is
//! `lightprobe sim-uvc`, a UVC webcam served over USB/IP to the kernel's
//! `vhci-hcd`, the simulator behind it.
//!
//! The `vm_` tests are ignored on the host, which cannot load kernel
//! modules: `tools/vivid-test` boots Debian's kernel in a QEMU VM, loads
//! `vhci-hcd` and `uvcvideo`, and runs them there (one emulated CPU, so they
//! keep to the driver path: 320×240 YUYV). They leave what they captured and
//! the server's records in `LIGHTPROBE_UVC_OUT`, which the VM hands back; the
//! `host_` tests then merge and score it on the host.
//!
//! One conformance check ([`conformance::check`]) runs against the
//! in-process simulator here and against `sim-uvc` through `uvcvideo` in the
//! VM, and must pass on both.

#[path = "uvc/conformance.rs"]
mod conformance;
#[path = "uvc/server.rs"]
mod server;
#[path = "uvc/service.rs"]
mod service;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use lightprobe::camera::sim::uvc::mode_params;
use lightprobe::camera::sim::uvc::probe::Probe;
use lightprobe::camera::sim::{SimCamera, SimParams, SimPixelFormat};
use lightprobe::camera::v4l2::{V4l2Camera, V4l2Options};
use lightprobe::camera::Camera;
use lightprobe::config::Config;
use lightprobe::envmap::{Environment, ProceduralSky};
use lightprobe::manifest::Manifest;
use server::{bin, last_stream, out_dir, record_lines, sent_frame, sent_frames, Server, CONFIG};

/// The exposure latency of the simulated sensor (`[sim] latency_frames`).
const LATENCY: usize = 3;

fn config() -> Config {
    Config::parse(CONFIG, Path::new("configs/sim-uvc.toml")).expect("configs/sim-uvc.toml parses")
}

/// The in-process simulator in the mode `sim-uvc` streams in the VM
/// (320×240), with the host's buffer queue modelled as the webcam profile
/// does (`queued_buffers`).
fn in_process_camera() -> SimCamera {
    let cfg = config();
    let mut p = mode_params(&cfg.sim, &Probe::default());
    p.queued_buffers = cfg.sim.queued_buffers;
    p.latency_frames = cfg.sim.latency_frames;
    SimCamera::new(p, &Environment::Procedural(ProceduralSky::default())).unwrap()
}

/// `sim-uvc`'s node opened as the V4L2 backend opens any webcam.
fn uvc_camera(node: &Path) -> V4l2Camera {
    let mut o = V4l2Options::new(node);
    (o.width, o.height, o.buffer_count) = (320, 240, 4);
    o.dynamic_framerate = Some(true);
    o.gain_raw_per_unity = Some(16.0);
    V4l2Camera::open(o).unwrap_or_else(|e| panic!("open {}: {e}", node.display()))
}

/// Runs the `lightprobe` binary; its stdout, or a panic with its stderr.
fn run(args: &[&str]) -> String {
    let out = Command::new(bin()).args(args).output().expect("run lightprobe");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(
        out.status.success(),
        "lightprobe {args:?}: {}\n{stdout}\n{stderr}",
        out.status
    );
    println!("{stdout}");
    stdout.into_owned()
}

#[test]
fn the_in_process_simulator_conforms() {
    let mut cam = in_process_camera();
    let truth = cam.truth();
    let interval = cam.info().limits.frame_interval;
    let truth = |seq| {
        truth.frame(seq).map(|t| conformance::Truth {
            exposure: t.exposure,
            at: t.start,
        })
    };
    let r = conformance::check(&mut cam, &truth, LATENCY, interval, Duration::ZERO);
    println!("{r:?}");
    // The virtual clock: exactly the nominal interval, or the exposure.
    assert_eq!((r.stale.len(), r.stamp_error), (4, Duration::ZERO));
    assert_eq!(r.interval, interval);
    assert_eq!(r.long_interval, Duration::from_micros(204_700));
}

#[test]
#[ignore = "needs vhci-hcd and uvcvideo: tools/vivid-test runs it in a VM"]
fn vm_sim_uvc_conforms_through_uvcvideo() {
    let s = Server::start("conformance", &[]);
    let mut cam = uvc_camera(&s.node);
    let card = cam.info().model.clone();
    assert!(
        card.starts_with("lightprobe sim-uvc"),
        "uvcvideo's card name starts with the USB product: {card:?}"
    );
    let rec = s.record.clone();
    let truth = move |seq: u64| {
        sent_frame(&rec, seq).map(|f| conformance::Truth {
            exposure: f.exposure,
            at: Duration::from_micros(f.sent_us),
        })
    };
    let interval = cam.info().limits.frame_interval;
    // 333 333 × 100 ns committed; uvcvideo simplifies it to 1/30 s.
    assert!(
        interval.abs_diff(Duration::from_secs(1) / 30) < Duration::from_micros(1),
        "{interval:?}"
    );
    // uvcvideo stamps a buffer as its first payload arrives; the server
    // records the moment before it sends it, on the same clock.
    let r = conformance::check(&mut cam, &truth, LATENCY, interval, Duration::from_millis(5));
    println!("through uvcvideo: {r:?}");
    let report = format!(
        "stale frames after a drain {:?} (in process: [0, {LATENCY}, {LATENCY}, {LATENCY}]); mean frame interval \
         {:?} at 5 ms, {:?} at 204.7 ms; timestamp intervals within {:?} of the record's\n",
        r.stale, r.interval, r.long_interval, r.stamp_error
    );
    std::fs::write(out_dir().join("conformance.txt"), report).unwrap();
}

#[test]
#[ignore = "needs vhci-hcd and uvcvideo: tools/vivid-test runs it in a VM"]
fn vm_devices_lists_the_camera_from_sysfs_and_libusb() {
    let s = Server::start("devices", &[]);
    let v: serde_json::Value = serde_json::from_str(&run(&["devices", "--json"])).unwrap();
    let nodes = v["v4l2"].as_array().unwrap();
    let ours = nodes.iter().find(|n| n["node"] == s.node.to_str().unwrap());
    let ours = ours.unwrap_or_else(|| panic!("{} not listed: {v}", s.node.display()));
    assert_eq!(ours["usb"], "1209:0001", "{v}");
    let bus = v["usb_bus"].as_array().unwrap_or_else(|| panic!("libusb: {v}"));
    assert!(
        bus.iter()
            .any(|d| d.as_str().is_some_and(|d| d.starts_with("1209:0001"))),
        "{v}"
    );
}

#[test]
#[ignore = "needs vhci-hcd and uvcvideo: tools/vivid-test runs it in a VM"]
fn vm_measure_latency_finds_the_simulated_latency_through_the_driver() {
    let s = Server::start("latency", &[]);
    let profile = s.dir.join("profile.toml");
    let cfg = s.config();
    let out = run(&[
        "measure-latency",
        "--config",
        cfg.to_str().unwrap(),
        "--trials",
        "3",
        "--write-profile",
        profile.to_str().unwrap(),
    ]);
    let n: usize = out
        .split("settle_frames = ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no settle_frames in {out:?}"));
    assert!(
        (LATENCY..=LATENCY + 2).contains(&n),
        "measured {n} settle frames through the driver; the sensor's latency is {LATENCY}"
    );
    assert!(std::fs::read_to_string(&profile)
        .unwrap()
        .contains(&format!("settle_frames = {n}")));
}

/// The one capture folder under `dir`.
fn capture_folder(dir: &Path) -> PathBuf {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("manifest.json").is_file())
        .collect();
    assert_eq!(found.len(), 1, "{found:?}");
    found.remove(0)
}

#[test]
#[ignore = "needs vhci-hcd and uvcvideo: tools/vivid-test runs it in a VM"]
fn vm_capture_brackets_the_papers_stops_and_the_manifest_matches_the_record() {
    let s = Server::start("capture", &[]);
    let (cfg, caps) = (s.config(), s.dir.join("caps"));
    run(&[
        "capture",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        caps.to_str().unwrap(),
        "--bracket-only",
    ]);
    let m = Manifest::read(&capture_folder(&caps).join("manifest.json")).unwrap();
    let sent = sent_frames(&s.record);
    let stream = last_stream(&s.record);
    let stops: Vec<&str> = m.frames.iter().map(|f| f.stop_label.as_str()).collect();
    println!("{} frames: {stops:?}", m.frames.len());
    for f in &m.frames {
        let r = sent
            .get(&(stream, f.seq))
            .unwrap_or_else(|| panic!("frame {} ({}) is not in the record", f.seq, f.file));
        assert_eq!(
            (Duration::from_secs_f64(f.exposure_s).as_micros(), f.gain),
            (r.exposure.as_micros(), r.gain),
            "frame {} of stop {}: the manifest's applied exposure against what the camera did",
            f.seq,
            f.stop_label
        );
    }
    // Six stops; the three past the camera's 0.2047 s are stacks.
    assert_eq!(m.frames.iter().map(|f| f.stop).max(), Some(5));
    assert!(
        m.frames.iter().filter(|f| f.stop == 5).count() >= 9,
        "2 s = 10 × 0.2047 s"
    );
    drop(s);
    // For the host's merge and scoring.
    std::fs::write(out_dir().join("capture/done"), "").unwrap();
}

#[test]
#[ignore = "scores what the VM captured: tools/vivid-test runs it on the host after the VM"]
fn host_the_uvc_capture_merges_as_accurately_as_the_in_process_simulator() {
    use lightprobe::bench::hdr::{quantile, scored_pixels};
    let vm = out_dir().join("capture");
    assert!(vm.join("done").exists(), "no VM capture in {}", vm.display());
    let work = tempfile::tempdir().unwrap();
    let cfg = config();
    let mut sim = mode_params(&cfg.sim, &Probe::default());
    sim.queued_buffers = cfg.sim.queued_buffers;
    sim.latency_frames = cfg.sim.latency_frames;
    // The same scene, mode and bracket in process: through YUYV as a webcam
    // sends it, and as the sensor's RGB.
    let mut folders = vec![("uvcvideo", capture_folder(&vm.join("caps")))];
    for (what, format) in [
        ("in-process YUYV", SimPixelFormat::Yuyv),
        ("in-process RGB", SimPixelFormat::Rgb),
    ] {
        let sim = SimParams {
            pixel_format: format,
            ..sim.clone()
        };
        let text = CONFIG.replace("backend = \"v4l2\"", "backend = \"sim\"");
        let text = text.split("\n[sim]").next().unwrap().to_string();
        let table = toml::Table::from_iter([("sim".to_string(), toml::Value::try_from(&sim).unwrap())]);
        let text = format!(
            "{text}\n[output]\nwrite_truth = false\n{}",
            toml::to_string(&table).unwrap()
        );
        let dir = work.path().join(format!("{format:?}"));
        std::fs::create_dir_all(&dir).unwrap();
        let (config, caps) = (dir.join("in-process.toml"), dir.join("caps"));
        std::fs::write(&config, text).unwrap();
        let (c, o) = (config.to_str().unwrap(), caps.to_str().unwrap());
        run(&["capture", "--config", c, "--out", o, "--bracket-only"]);
        folders.push((what, capture_folder(&caps)));
    }
    let truth = SimCamera::new(sim, &Environment::Procedural(ProceduralSky::default()))
        .unwrap()
        .truth();
    let mut rows = Vec::new();
    for (what, folder) in folders {
        let exr = work.path().join(format!("{}.exr", rows.len()));
        let list = folder.join("manifest.json");
        run(&[
            "merge",
            "--list",
            list.to_str().unwrap(),
            "--out",
            exr.to_str().unwrap(),
        ]);
        let map = lightprobe::io::exr::read_radiance_exr(&exr).unwrap();
        let e: Vec<f64> = scored_pixels(&map, &truth).iter().map(|p| p.rel_error).collect();
        let (median, p95) = (quantile(e.clone(), 0.5), quantile(e, 0.95));
        println!("{what}: radiance error median {median:.4}, p95 {p95:.4}");
        rows.push((median, p95));
    }
    let [(um, up), (ym, yp), (rm, rp)] = [rows[0], rows[1], rows[2]];
    std::fs::write(
        out_dir().join("merge-accuracy.txt"),
        format!(
            "radiance error (median, p95): through uvcvideo {um:.4}, {up:.4}; in process through YUYV \
             {ym:.4}, {yp:.4}; in process as RGB {rm:.4}, {rp:.4}\n"
        ),
    )
    .unwrap();
    // RGB meets the HDR stage's bar; YUYV costs accuracy (chroma shared by
    // pixel pairs at the ball's sharp reflections), the same through the
    // driver as in process.
    assert!(
        rm <= 0.01 && rp <= 0.03,
        "in process as RGB: median {rm:.4} p95 {rp:.4}"
    );
    let same = |a: f64, b: f64| (a - b).abs() <= 0.15 * b + 0.001;
    assert!(
        same(um, ym) && same(up, yp),
        "through uvcvideo: median {um:.4} p95 {up:.4}; in process through YUYV: {ym:.4} / {yp:.4}"
    );
}

#[test]
#[ignore = "needs vhci-hcd and uvcvideo: tools/vivid-test runs it in a VM"]
fn vm_the_record_logs_every_control_write_the_driver_made() {
    let s = Server::start("controls", &[]);
    let mut cam = uvc_camera(&s.node);
    cam.set_exposure(Duration::from_millis(20)).unwrap();
    cam.set_gain(2.0).unwrap();
    let lines = record_lines(&s.record);
    let writes: Vec<(String, i64)> = lines
        .iter()
        .filter(|v| v["event"] == "control")
        .map(|v| (v["name"].as_str().unwrap().to_string(), v["value"].as_i64().unwrap()))
        .collect();
    println!("{writes:?}");
    // The backend's setup: manual exposure first, auto white balance off.
    let at = |n: &str, v: i64| writes.iter().position(|w| w.0 == n && w.1 == v);
    let manual = at("auto_exposure", 1).expect("manual mode written");
    assert!(
        manual < at("exposure_time_absolute", 200).expect("20 ms = 200 units"),
        "{writes:?}"
    );
    assert!(
        at("white_balance_automatic", 0).is_some() && at("gain", 32).is_some(),
        "{writes:?}"
    );
}

#[test]
#[ignore = "needs vhci-hcd and uvcvideo: tools/vivid-test runs it in a VM"]
fn vm_serve_survives_an_unplug_and_resets_a_hung_camera_through_its_usb_port() {
    service::unplugged_then_hung();
}

#[test]
#[ignore = "needs vhci-hcd and uvcvideo: tools/vivid-test runs it in a VM"]
fn vm_the_live_video_source_streams_from_it_stamped_at_mid_exposure() {
    use lightprobe::camera::v4l2::{V4l2Video, V4l2VideoConfig};
    use lightprobe::camera::video::VideoSource;
    let s = Server::start("live", &[]);
    let mut cfg = V4l2VideoConfig::mono(s.node.clone(), 10.0);
    (cfg.width, cfg.height) = (320, 240);
    let mut video = V4l2Video::open(&cfg).unwrap_or_else(|e| panic!("open {}: {e}", s.node.display()));
    let what = video.describe();
    println!("live video: {what}");
    assert_eq!((video.eyes(), video.size()), (1, (320, 240)));
    let exposure = video.exposure();
    assert_eq!(
        exposure,
        Duration::from_millis(10),
        "locked at the configured exposure: {what}"
    );
    let frames: Vec<_> = (0..12)
        .map(|i| {
            video
                .next_frame(Duration::from_secs(5))
                .unwrap_or_else(|e| panic!("frame {i}: {e}"))
                .unwrap_or_else(|| panic!("frame {i}: none within 5 s"))
        })
        .collect();
    for f in &frames[4..] {
        let r = sent_frame(&s.record, f.seq).unwrap_or_else(|| panic!("frame {} not in the record", f.seq));
        assert_eq!(
            r.exposure, exposure,
            "frame {}: the camera had the locked exposure",
            f.seq
        );
        // uvcvideo stamps the buffer as its first payload arrives, just after
        // the server sends it, which is when the exposure has ended; the
        // source takes the flag (start of exposure) at its word.
        let sent_at = Duration::from_micros(r.sent_us);
        println!("seq {}: captured {:?}, sent {:?}", f.seq, f.captured, sent_at);
        assert!(
            f.captured.abs_diff(sent_at + exposure / 2) < Duration::from_millis(5),
            "frame {}: captured {:?}, first payload sent {:?}",
            f.seq,
            f.captured,
            sent_at
        );
        let eye = &f.eyes[0];
        let (lo, hi) = (eye.codes.iter().min().unwrap(), eye.codes.iter().max().unwrap());
        assert!(hi - lo > 50, "frame {}: an image, codes {lo}..={hi}", f.seq);
    }
}
