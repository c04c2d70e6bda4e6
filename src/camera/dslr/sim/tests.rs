//! End-to-end tests of the simulated DSLR rig: [`DslrCamera`] firing the
//! simulated body through the real shutter over the simulated port.

use super::*;
use crate::camera::dslr::{DslrCamera, DslrConfig, DslrMode};
use crate::camera::Camera;
use crate::shutter::sim::{sim_shutter, SimDevice, SimPortConfig, SimProbe};
use crate::shutter::{Line, ShutterTiming, Wiring};
use std::path::Path;

/// A flat 8×6 image whose value is proportional to the exposure.
fn flat(bits: u8) -> RenderFn {
    Box::new(move |t, _iso| {
        let max = ((1u32 << bits) - 1) as f64;
        let v = (t.as_secs_f64() * 400.0 * max / 255.0).min(max) as u16;
        Ok(Frame {
            seq: 0,
            timestamp: Duration::ZERO,
            width: 8,
            height: 6,
            bit_depth: bits,
            pixels: vec![v; 144],
            reported: None,
        })
    })
}

fn truth(t: &TruthLog) -> Vec<Duration> {
    t.lock().unwrap_or_else(|p| p.into_inner()).clone()
}

fn dslr_config(dir: &Path, mode: DslrMode) -> DslrConfig {
    let mut c = DslrConfig::new(dir, mode);
    c.poll_interval = Duration::from_millis(5);
    c.frame_timeout = Duration::from_millis(300);
    c.arm_quiet = Duration::from_millis(10);
    c
}

fn open(wiring: Wiring, faults: Option<usize>, sink: ShotSink) -> (Box<dyn crate::shutter::Shutter>, SimProbe) {
    let mut port = SimPortConfig::new(SimDevice::for_wiring(&wiring));
    port.disconnect_after_writes = faults;
    let (s, probe) = sim_shutter(wiring, ShutterTiming::default(), port, sink).expect("shutter");
    (Box::new(s), probe)
}

fn speeds() -> SimBodyMode {
    SimBodyMode::Body {
        speeds: [200u32, 30, 2]
            .iter()
            .map(|&n| Duration::from_secs_f64(1.0 / n as f64))
            .collect(),
    }
}

#[test]
fn three_shot_bracket_reports_body_truth_not_plan() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (body, log) = SimDslrBody::new(
        SimBodyConfig::new(dir.path(), speeds(), BodyFormat::Jpeg { quality: 95 }),
        flat(8),
    );
    let (shutter, probe) = open(Wiring::default(), None, body.into_sink());
    let mut cam = DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Body)).expect("arm");
    let plan = [
        Duration::from_millis(10),
        Duration::from_millis(100),
        Duration::from_secs(1),
    ];
    let mut got = Vec::new();
    for p in plan {
        assert_eq!(cam.set_exposure(p).expect("set"), p);
        let f = cam.next_frame().expect("frame");
        assert_eq!((f.width, f.height, f.bit_depth), (8, 6, 8));
        got.push((f.reported.as_ref().expect("exif").exposure, f.at(0, 0, 1)));
    }
    let t = truth(&log);
    assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), t);
    assert_ne!(t, plan);
    assert!(
        got[0].1 < got[1].1 && got[1].1 < got[2].1,
        "brightness follows exposure {got:?}"
    );
    assert_eq!(probe.log().shots.len(), 3);
    assert_eq!(cam.info().width, 8);
}

#[test]
fn bulb_jitter_is_reflected_in_exif() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mode = SimBodyMode::Bulb {
        jitter: Duration::from_millis(3),
    };
    let (body, log) = SimDslrBody::new(SimBodyConfig::new(dir.path(), mode, BodyFormat::Png16), flat(12));
    let wiring = Wiring::Direct {
        focus: Some(Line::Dtr),
        shutter: Line::Rts,
    };
    let (shutter, _) = open(wiring, None, body.into_sink());
    let mut cam = DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Bulb)).expect("arm");
    let hold = cam.set_exposure(Duration::from_micros(500_400)).expect("bulb");
    assert_eq!(hold, Duration::from_millis(500));
    let frames: Vec<Frame> = (0..3).map(|_| cam.next_frame().expect("frame")).collect();
    let t = truth(&log);
    assert_eq!(t.len(), 4, "the glitch shot plus three");
    for (f, actual) in frames.iter().zip(&t[1..]) {
        assert_eq!(f.bit_depth, 16);
        assert_eq!(f.reported.as_ref().map(|r| r.exposure), Some(*actual));
        assert!(actual.abs_diff(hold) < Duration::from_millis(20), "{actual:?}");
    }
    assert!(t[1..].iter().any(|a| *a != hold), "jitter shows: {t:?}");
}

#[test]
fn direct_wiring_open_glitch_file_is_not_a_frame() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (body, log) = SimDslrBody::new(SimBodyConfig::new(dir.path(), speeds(), BodyFormat::Png8), flat(8));
    let wiring = Wiring::Direct {
        focus: None,
        shutter: Line::Dtr,
    };
    let (shutter, probe) = open(wiring, None, body.into_sink());
    // The open glitch fired the camera before it was armed.
    assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 1);
    assert_eq!(probe.log().shots.len(), 1);
    let mut cam = DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Body)).expect("arm");
    let a = cam.next_frame().expect("frame 1").reported.expect("exif").exposure;
    let b = cam.next_frame().expect("frame 2").reported.expect("exif").exposure;
    assert_eq!(truth(&log), [Duration::from_millis(5), a, b]);
    assert_eq!((a, b), (truth(&log)[1], truth(&log)[2]));
    assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 3);
}

#[test]
fn port_disconnect_mid_bracket() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (body, _) = SimDslrBody::new(SimBodyConfig::new(dir.path(), speeds(), BodyFormat::Png8), flat(8));
    let (shutter, _) = open(Wiring::default(), Some(4), body.into_sink());
    let mut cam = DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Body)).expect("arm");
    cam.next_frame().expect("frame 1");
    let e = cam.next_frame().expect_err("gone");
    assert!(matches!(e, CameraError::Disconnected { .. }), "{e}");
    assert!(e.to_string().contains("sim-shutter"), "{e}");
}

#[test]
fn timeout_when_no_file_arrives() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (shutter, _) = open(Wiring::default(), None, Box::new(|_| Ok(())));
    let mut cam = DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Bulb)).expect("arm");
    cam.set_exposure(Duration::from_millis(50)).expect("bulb");
    let e = cam.next_frame().expect_err("no file");
    assert!(
        matches!(e, CameraError::Timeout { waited, .. } if waited == Duration::from_millis(300)),
        "{e}"
    );
}

#[test]
fn corrupt_or_exif_less_files_are_clear_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(dir.path().join("OLD_0001.jpg"), b"junk from before arming").expect("write");
    let d = dir.path().to_path_buf();
    let mut n = 0;
    let sink: ShotSink = Box::new(move |_| {
        n += 1;
        let (name, bytes) = if n == 1 {
            ("IMG_0001.jpg", b"\xFF\xD8\xFF\xE1 not really a jpeg".to_vec())
        } else {
            let mut png = Vec::new();
            image::RgbImage::new(2, 2)
                .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
                .map_err(|e| CameraError::BadData {
                    camera: "t".into(),
                    detail: e.to_string(),
                })?;
            ("IMG_0002.png", png)
        };
        crate::io::atomic::write_atomic(&d.join(name), &bytes).map_err(camera_error)
    });
    let (shutter, _) = open(Wiring::default(), None, sink);
    let mut cam = DslrCamera::new(shutter, dslr_config(dir.path(), DslrMode::Body)).expect("arm");
    let e = cam.next_frame().expect_err("corrupt").to_string();
    assert!(e.contains("IMG_0001.jpg") && e.contains("cannot decode"), "{e}");
    let e = cam.next_frame().expect_err("no exif").to_string();
    assert!(e.contains("IMG_0002.png") && e.contains("no EXIF"), "{e}");
}

#[test]
fn the_mode_dial_sets_the_next_brackets_speeds_from_the_first() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (mut body, log) = SimDslrBody::new(SimBodyConfig::new(dir.path(), speeds(), BodyFormat::Png8), flat(8));
    let dial = body.dial();
    let shot = |i| ShotEvent {
        index: i,
        at: Duration::ZERO,
        held: Duration::from_millis(100),
    };
    // A stray shot (an open glitch) takes the first speed…
    body.on_shot(shot(0)).expect("shot");
    // …and the dial starts the next bracket's sequence from its first.
    let next = [Duration::from_secs(1), Duration::from_secs(2)];
    dial.set(SimBodyMode::Body { speeds: next.to_vec() });
    for i in 1..4 {
        body.on_shot(shot(i)).expect("shot");
    }
    assert_eq!(truth(&log), [Duration::from_millis(5), next[0], next[1], next[0]]);
}
