//! The live see-through loop on the simulated stereo HMD (GPU-rendered,
//! lavapipe in CI), at 2×320×240 on the virtual clock: the loop reads only
//! `configs/hmd-sim/` (what `tools/hmd-sim-calibrate` measured); the
//! simulator's truth scores it.

use std::path::Path;
use std::time::Duration;

use glam::DVec3;
use lightprobe::camera::sim::hmd::{Motion, SimHmd};
use lightprobe::camera::video::{Clock, VideoSource};
use lightprobe::envmap::LatLongMap;
use lightprobe::image::Image;
use lightprobe::render::gpu::Gpu;
use lightprobe::render::hmd::HmdProfile;
use lightprobe::render::live::Illumination;
use lightprobe::render::seethrough::pose::PoseState;
use lightprobe::render::seethrough::report::LiveReport;
use lightprobe::render::seethrough::run::{LiveInputs, LiveLoop, Scorer, Truth};
use lightprobe::render::seethrough::track::ArucoTracker;
use lightprobe::render::session::Model;
use lightprobe::render::simhmd::{GpuSimHmd, SimHmdSource};
use lightprobe::track::{marker_corners, MarkerTracker};

fn profile(motion: Motion) -> HmdProfile {
    let mut p = HmdProfile::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/hmd-sim.toml"))).unwrap();
    p.sim.as_mut().unwrap().head.motion = motion;
    p
}

fn hmd(p: &HmdProfile) -> SimHmd {
    lightprobe::capture::sim_hmd(p.sim.as_ref().unwrap(), p.scene.as_deref()).unwrap()
}

/// A uniform probe of `rgb` (E/π, the video's units) and one light.
fn probe(name: &str, rgb: [f32; 3]) -> Illumination {
    Illumination {
        name: name.into(),
        position: DVec3::ZERO,
        diffuse: LatLongMap(Image {
            width: 32,
            height: 16,
            pixels: vec![rgb; 32 * 16],
        }),
        glossy: None,
        lights: vec![lightprobe::illum::lights::Light {
            // Unit, from the marker's front and above.
            direction: [-0.3, 0.8, 0.52].map(|v| v / (0.3f64 * 0.3 + 0.64 + 0.52 * 0.52).sqrt()),
            irradiance: [3000.0; 3],
            solid_angle: 0.01,
        }],
    }
}

fn scorer(h: &SimHmd) -> Scorer {
    let h = h.clone();
    Box::new(move |t| {
        let (w, _, _) = h.marker.as_ref()?;
        Some(Truth {
            eye_from_marker: [0, 1].map(|e| h.params.world_from_eye(e, t).inverse().compose(w)),
            cameras: h.cameras.clone(),
        })
    })
}

/// The loop's inputs on `source`: the ArUco tracker on the measured left
/// lens, the grey first probe, no feed, no scorer.
fn inputs(p: &HmdProfile, source: Box<dyn VideoSource>, clock: Clock) -> LiveInputs {
    let m = p.measured.as_ref().unwrap();
    LiveInputs {
        source,
        clock,
        tracker: Some(Box::new(
            ArucoTracker::new(m.cameras[0].clone(), &p.live.marker).unwrap(),
        )),
        fixed_pose: None,
        illumination: probe("first", [2000.0; 3]),
        feed: None,
        scorer: None,
        out_dir: None,
        slow_sample_ms: 0.0,
    }
}

struct Run {
    report: LiveReport,
}

fn run(p: &HmdProfile, frames: u64, tweak: impl FnOnce(&mut LiveInputs)) -> Run {
    run_faulty(p, frames, |s| s, tweak)
}

/// [`run`] with faults injected into the simulated source.
fn run_faulty(
    p: &HmdProfile,
    frames: u64,
    faults: impl FnOnce(SimHmdSource) -> SimHmdSource,
    tweak: impl FnOnce(&mut LiveInputs),
) -> Run {
    let gpu = Gpu::headless().unwrap();
    let h = hmd(p);
    let clock = Clock::new_virtual();
    let source = faults(SimHmdSource::new(
        GpuSimHmd::new(&gpu, h.clone()).unwrap(),
        clock.clone(),
    ));
    let mut inputs = LiveInputs {
        scorer: Some(scorer(&h)),
        ..inputs(p, Box::new(source), clock)
    };
    tweak(&mut inputs);
    let model = Box::leak(Box::new(Model::load(None).unwrap()));
    let gpu = Box::leak(Box::new(gpu));
    let mut lp = LiveLoop::new(gpu, p, model, inputs).unwrap();
    Run {
        report: lp.run(frames).unwrap(),
    }
}

#[test]
fn at_rest_the_objects_sit_on_the_marker_within_half_a_pixel_in_each_eye() {
    let r = run(&profile(Motion::Still), 6, |_| {}).report;
    assert_eq!(r.tracked, 6, "{}", r.summary());
    for e in 0..2 {
        let reg = r.registration_px[e];
        assert!(reg.max <= 0.5, "eye {e}: {reg:?}\n{}", r.summary());
        // At rest the world and the video agree.
        assert!((r.world_px[e].mean - reg.mean).abs() < 1e-6);
    }
    assert!(
        r.latency_ms.max == 12.0 && r.latency_ms.p50 == 12.0,
        "{:?}",
        r.latency_ms
    );
}

#[test]
fn in_motion_the_error_is_latency_times_angular_speed_and_prediction_shrinks_it() {
    let pan = Motion::Pan {
        deg_per_s: 20.0,
        start_deg: -4.0,
    };
    let frames = 16;
    let plain = run(&profile(pan.clone()), frames, |_| {}).report;
    let mut p = profile(pan);
    p.live.predict = true;
    let predicted = run(&p, frames, |_| {}).report;
    // After the tracker's lag has filled: the pose drawn is frame k − 1's,
    // shown 12 ms after frame k's capture.
    let steady = |r: &LiveReport| -> Vec<(f64, f64, f64)> {
        r.per_frame
            .iter()
            .skip(3)
            .filter_map(|f| {
                let age_s = (f.captured_ms + f.latency_ms - (f.captured_ms - 1e3 / 60.0)) * 1e-3;
                Some((f.world_px?[0], f.head_deg_per_s?, age_s))
            })
            .collect()
    };
    let fx = plain_fx();
    for (err, speed, age) in steady(&plain) {
        let expect = speed.to_radians() * age * fx;
        assert!(
            (err - expect).abs() <= 0.2 * expect,
            "error {err:.2} px against latency × angular speed × f = {expect:.2} px\n{}",
            plain.summary()
        );
    }
    let mean = |r: &LiveReport| r.world_px[0].mean;
    assert!(
        mean(&predicted) < 0.5 * mean(&plain),
        "prediction: {} vs {} px",
        mean(&predicted),
        mean(&plain)
    );
}

fn plain_fx() -> f64 {
    profile(Motion::Still).measured.unwrap().cameras[0].fx
}

#[test]
fn a_lost_marker_is_held_then_hidden_and_shown_again_when_found() {
    // A sway wide enough to turn the marker out of view and back.
    let mut p = profile(Motion::Sway {
        yaw_deg: 45.0,
        pitch_deg: 0.0,
        period_s: 1.0,
        shift_m: [0.0; 3],
    });
    p.live.hold_ms = 50.0;
    let r = run(&p, 50, |_| {}).report;
    let states: Vec<PoseState> = r.per_frame.iter().map(|f| f.pose).collect();
    let first_lost = states
        .iter()
        .position(|s| *s != PoseState::Tracked)
        .expect("the marker leaves the view");
    // Held for 50 ms after the last frame it was found in (lag 1: that
    // frame's result is the one before), then hidden.
    let last_found_ms = r.per_frame[first_lost - 1].captured_ms - 1e3 / 60.0;
    for f in &r.per_frame[first_lost..] {
        if f.pose == PoseState::Tracked {
            break;
        }
        let held = f.captured_ms - last_found_ms <= 50.0 + 1e-6;
        assert_eq!(
            f.pose,
            if held { PoseState::Held } else { PoseState::Hidden },
            "frame {}",
            f.frame
        );
    }
    assert!(r.hidden > 0 && r.held > 0, "{}", r.summary());
    let back = states[first_lost..].iter().position(|s| *s == PoseState::Tracked);
    assert!(back.is_some(), "the marker comes back into view: {states:?}");
}

#[test]
fn the_budget_drops_samples_for_a_slow_pass_and_late_means_over_budget() {
    let mut p = profile(Motion::Still);
    p.live.target_hz = 2.0;
    p.live.max_samples = 8;
    p.live.max_shadow_lights = 1;
    let r = run(&p, 20, |i| i.slow_sample_ms = 80.0).report;
    let c = r.choice;
    assert!(c.samples < 8, "{c:?}");
    let budget = r.budget_ms.unwrap();
    for f in &r.per_frame {
        let wall = f.upload_ms + f.render_ms + f.present_ms;
        assert_eq!(
            f.late,
            wall > budget,
            "frame {}: {wall} ms against {budget} ms",
            f.frame
        );
    }
}

#[test]
fn a_probe_swapped_in_mid_run_lights_the_next_frame() {
    let p = profile(Motion::Still);
    let dir = tempfile::tempdir().unwrap();
    let (tx, rx) = lightprobe::render::live::channel(2);
    let r = run(&p, 8, |i| {
        i.out_dir = Some(dir.path().to_path_buf());
        i.feed = Some(rx);
        // Sent when the virtual clock passes frame 3.
        let Clock::Virtual(v) = i.clock.clone() else {
            unreachable!()
        };
        std::thread::spawn(move || {
            while v.now() < Duration::from_millis(50) {
                std::thread::sleep(Duration::from_millis(1));
            }
            tx.send(probe("red", [6000.0, 500.0, 500.0])).unwrap();
        });
    })
    .report;
    assert_eq!(r.swaps.len(), 1, "{}", r.summary());
    let k = r.swaps[0] as usize;
    assert!((3..=5).contains(&k), "swapped at frame {k}");
    // The object's pixels (the sphere sits over the marker's centre) turn red.
    let red = |f: usize| {
        let img = lightprobe::io::png::read_png(&dir.path().join(format!("left/frame-{f:05}.png"))).unwrap();
        let (w, h) = (img.width as usize, img.height as usize);
        let mut best = 0.0f64;
        for y in 0..h {
            for x in 0..w {
                let i = 3 * (y * w + x);
                let (r, g) = (img.pixels[i] as f64, img.pixels[i + 1] as f64);
                best = best.max(r - g);
            }
        }
        best
    };
    assert!(red(k - 1) < 40.0, "before the swap: {}", red(k - 1));
    assert!(red(k) > 80.0, "the frame after the swap shows it: {}", red(k));
}

#[test]
fn the_simulated_eyes_see_the_marker_where_the_truth_puts_it_with_disparity_f_b_over_z() {
    let p = profile(Motion::Still);
    let h = hmd(&p);
    let gpu = Gpu::headless().unwrap();
    let mut src = SimHmdSource::new(GpuSimHmd::new(&gpu, h.clone()).unwrap(), Clock::new_virtual()).with_noise(false);
    let f = src.next_frame(Duration::from_secs(5)).unwrap().unwrap();
    let truth = src.truth(f.seq);
    let side = p.live.marker.side_m;
    let mut found = Vec::new();
    for e in 0..2 {
        let t = MarkerTracker::new(h.cameras[e].clone(), &p.live.marker.dictionary, side).unwrap();
        let m = t.detect(&f.eyes[e].grey8()).unwrap();
        let m = m.iter().find(|m| m.id == p.live.marker.id).expect("marker found");
        let em = truth.eye_from_marker.unwrap()[e];
        for (c, q) in marker_corners(side).iter().zip(m.corners) {
            let want = h.cameras[e].project(em.apply(*c)).unwrap();
            assert!((q - want).length() < 0.5, "eye {e}: corner at {q}, truth {want}");
        }
        found.push(m.corners);
    }
    // Disparity: each right-eye corner, undistorted and turned into the
    // left eye's orientation, against its left-eye twin: f·B/Z.
    let rl = h.params.right_from_left();
    let lr = rl.inverse();
    let (cl, cr) = (&h.cameras[0], &h.cameras[1]);
    let em = truth.eye_from_marker.unwrap()[0];
    for (k, c) in marker_corners(side).iter().enumerate() {
        let z = em.apply(*c).z;
        let ray_l = cl.unproject(found[0][k]);
        let ray_r = lr.rotate(cr.unproject(found[1][k]));
        let xl = cl.fx * ray_l.x / ray_l.z;
        let xr = cl.fx * ray_r.x / ray_r.z;
        // The baseline along the left eye's x.
        let b = lr.translation.x;
        let want = cl.fx * b / z;
        assert!(
            ((xl - xr) - want).abs() < 0.5,
            "corner {k}: disparity {} px, f·B/Z {want} px",
            xl - xr
        );
    }
}

#[test]
fn a_camera_that_stalls_or_disconnects_is_shown_stale_and_counted_and_the_loop_resumes() {
    let mut p = profile(Motion::Still);
    p.live.frame_timeout_ms = 20.0;
    let r = run_faulty(&p, 16, |s| s.with_stall(3..6).with_disconnect(8..10), |_| {}).report;
    let stale: Vec<u64> = r.per_frame.iter().filter(|f| f.stale).map(|f| f.frame).collect();
    assert!(!stale.is_empty() && r.stale == stale.len() as u64, "{}", r.summary());
    // Every stale frame shows the last good frame again, and fresh ones
    // come after both faults.
    for f in r.per_frame.iter().filter(|f| f.stale) {
        let before = r
            .per_frame
            .iter()
            .rev()
            .find(|g| g.frame < f.frame && !g.stale)
            .unwrap();
        assert_eq!(
            f.seq, before.seq,
            "frame {} repeats video frame {}",
            f.frame, before.seq
        );
    }
    let seqs: Vec<u64> = r.per_frame.iter().filter(|f| !f.stale).map(|f| f.seq).collect();
    assert!(
        seqs.contains(&6) && seqs.contains(&10),
        "video resumes after each fault: {seqs:?}"
    );
    assert!(
        !seqs.iter().any(|s| (3..6).contains(s) || (8..10).contains(s)),
        "{seqs:?}"
    );
    let text = r.messages.join("\n");
    assert!(
        text.contains("no video") && text.contains("disconnected") && text.contains("video back"),
        "{text}"
    );
    assert_eq!(r.frames, 16);
}

#[test]
fn a_capture_landing_mid_run_through_the_daemon_lights_the_next_frame_and_none_is_late() {
    use std::sync::{Arc, Mutex};
    let mut p = profile(Motion::Still);
    // A generous budget: a frame is late only past it.
    p.live.target_hz = 1.0;
    let dir = tempfile::tempdir().unwrap();
    let d = crate::service::Daemon::start(dir.path(), "");
    let feed = lightprobe::render::live::subscribe(d.socket().to_path_buf(), None).unwrap();
    let (tx, rx) = lightprobe::render::live::channel(2);
    let arrived: Arc<Mutex<Option<Duration>>> = Arc::default();
    let gpu: &'static Gpu = Box::leak(Box::new(Gpu::headless().unwrap()));
    let h = hmd(&p);
    let clock = Clock::new_virtual();
    // The daemon's feed, with the virtual time each probe arrived at.
    let (a, c) = (arrived.clone(), clock.clone());
    std::thread::spawn(move || {
        for ill in feed.iter() {
            a.lock().unwrap().get_or_insert(c.now());
            if tx.send(ill).is_err() {
                return;
            }
        }
    });
    let source = SimHmdSource::new(GpuSimHmd::new(gpu, h.clone()).unwrap(), clock.clone()).with_noise(false);
    let inputs = LiveInputs {
        feed: Some(rx),
        ..inputs(&p, Box::new(source), clock)
    };
    let model: &'static Model = Box::leak(Box::new(Model::load(None).unwrap()));
    let mut lp = LiveLoop::new(gpu, &p, model, inputs).unwrap();
    let mut client = d.client();
    let a = client.send(serde_json::json!({"cmd": "capture", "stops": ["1/200", "1/30", "1/2"]}));
    assert_eq!(a["ok"], true, "{a}");
    let mut images = Vec::new();
    let deadline = std::time::Instant::now() + Duration::from_secs(240);
    while std::time::Instant::now() < deadline {
        let step = lp.step().unwrap().expect("a frame");
        let swapped = step.record.swapped;
        images.push((step.record, step.image));
        if swapped {
            // Two more frames after the swap.
            for _ in 0..2 {
                let s = lp.step().unwrap().unwrap();
                images.push((s.record, s.image));
            }
            break;
        }
    }
    let k = images.iter().position(|(r, _)| r.swapped).expect("the capture landed");
    assert!(k > 0, "it landed mid-run");
    let arrival = arrived.lock().unwrap().expect("arrival recorded").as_secs_f64() * 1e3;
    let interval = 1e3 / 60.0;
    assert!(
        images[k].0.captured_ms <= arrival + 2.0 * interval,
        "swapped at the frame captured {} ms; the probe arrived at {arrival} ms",
        images[k].0.captured_ms
    );
    // The still, noise-free video is the same before and after: what
    // changed is the lighting of the object.
    let diff = |a: &[[f32; 4]], b: &[[f32; 4]]| -> f64 {
        a.iter()
            .zip(b)
            .map(|(p, q)| (0..3).map(|c| (p[c] - q[c]).abs() as f64).sum::<f64>())
            .sum::<f64>()
    };
    let before = diff(&images[k - 1].1, &images[k.saturating_sub(2)].1);
    let after = diff(&images[k].1, &images[k - 1].1);
    assert!(
        after > 100.0 * before.max(1.0),
        "the new probe changes the frame: {after} vs {before}"
    );
    let late: Vec<_> = images
        .iter()
        .filter(|(r, _)| r.late)
        .map(|(r, _)| (r.frame, r.swapped, r.upload_ms, r.render_ms, r.present_ms))
        .collect();
    assert!(
        late.is_empty(),
        "no frame is late: (frame, swapped, upload, render, present ms) {late:?}"
    );
}

/// A camera that unplugs after its second frame and comes back only when
/// the loop opens it again.
struct Unplugged {
    inner: SimHmdSource,
    calls: u32,
    reopened: bool,
}

impl VideoSource for Unplugged {
    fn describe(&self) -> String {
        "an unplugged camera".into()
    }
    fn eyes(&self) -> usize {
        2
    }
    fn size(&self) -> (u32, u32) {
        self.inner.size()
    }
    fn next_frame(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<lightprobe::camera::video::VideoFrame>, lightprobe::CameraError> {
        self.calls += 1;
        if self.calls > 2 && !self.reopened {
            return Err(lightprobe::CameraError::Disconnected {
                camera: "test".into(),
                detail: "unplugged".into(),
            });
        }
        self.inner.next_frame(timeout)
    }
    fn reconnect(&mut self) -> Result<bool, lightprobe::CameraError> {
        self.reopened = true;
        Ok(true)
    }
}

#[test]
fn a_real_camera_that_disconnects_is_opened_again_and_the_loop_resumes() {
    let p = profile(Motion::Still);
    let gpu: &'static Gpu = Box::leak(Box::new(Gpu::headless().unwrap()));
    let h = hmd(&p);
    // The real clock: reconnecting is for devices, not the virtual clock.
    let clock = Clock::Monotonic;
    let source = Unplugged {
        inner: SimHmdSource::new(GpuSimHmd::new(gpu, h).unwrap(), clock.clone()),
        calls: 0,
        reopened: false,
    };
    let inputs = inputs(&p, Box::new(source), clock);
    let model: &'static Model = Box::leak(Box::new(Model::load(None).unwrap()));
    let r = LiveLoop::new(gpu, &p, model, inputs).unwrap().run(6).unwrap();
    let text = r.messages.join("\n");
    assert!(
        text.contains("disconnected") && text.contains("reopened") && text.contains("video back"),
        "{text}"
    );
    assert!(r.per_frame[2].stale && !r.per_frame[5].stale, "{}", r.summary());
}
