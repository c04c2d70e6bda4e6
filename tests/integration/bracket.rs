//! Bracketing against the simulator's truth: settling, latency, stacking,
//! ND, faults, `--auto` and latency measurement.

use std::time::Duration;

use lightprobe::bracket::auto::auto_plan;
use lightprobe::bracket::latency::measure_latency;
use lightprobe::bracket::{
    execute_bracket, plan_bracket, BracketReport, ExecOptions, Linearizer, RequestedStop, Roi, SettleCheck,
};
use lightprobe::camera::sim::{SimCamera, SimTruth};
use lightprobe::camera::Camera;
use lightprobe::config::AutoLimits;
use lightprobe::units::paper_stops;
use lightprobe::Error;

use crate::common::small_camera;

struct Shot {
    seq: u64,
    stop: usize,
    exposure: Duration,
    transmission: f64,
    clipped: f64,
}

fn roi(t: &SimTruth) -> Option<Roi> {
    Some(Roi {
        cx: t.ball.cx,
        cy: t.ball.cy,
        r: t.ball.radius,
    })
}

fn run(
    cam: &mut SimCamera,
    stops: &[RequestedStop],
    settle: u32,
    mains_hz: f64,
    lin: Option<&Linearizer>,
) -> Result<Vec<Shot>, Error> {
    run_reported(cam, stops, settle, mains_hz, lin).map(|(shots, _)| shots)
}

/// [`run`], with the executor's report.
fn run_reported(
    cam: &mut SimCamera,
    stops: &[RequestedStop],
    settle: u32,
    mains_hz: f64,
    lin: Option<&Linearizer>,
) -> Result<(Vec<Shot>, BracketReport), Error> {
    let truth = cam.truth();
    let plan = plan_bracket(stops, &cam.info().limits, 1.0, 1, false);
    let opts = ExecOptions {
        settle_frames: settle,
        window: 3,
        check: SettleCheck {
            mains_hz,
            linearizer: lin,
        },
        roi: roi(&truth),
        clip: 0.98,
        dark: 0.06,
        cancel: None,
    };
    let mut shots = Vec::new();
    let report = execute_bracket(
        cam,
        &plan,
        &opts,
        &mut |k| {
            shots.push(Shot {
                seq: k.frame.seq,
                stop: k.stop,
                exposure: k.exposure,
                transmission: k.transmission,
                clipped: k.stats.clipped,
            });
            Ok(())
        },
        &mut |_| {},
    )?;
    Ok((shots, report))
}

fn paper() -> Vec<RequestedStop> {
    paper_stops()
        .into_iter()
        .map(|exposure| RequestedStop { exposure, od: 0.0 })
        .collect()
}

fn assert_no_stale(truth: &SimTruth, shots: &[Shot]) {
    assert!(!shots.is_empty());
    for s in shots {
        let t = truth.frame(s.seq).expect("frame in truth log");
        assert_eq!(
            t.exposure, s.exposure,
            "frame {} of stop {} kept with a stale exposure",
            s.seq, s.stop
        );
        assert!((t.transmission - s.transmission).abs() < 1e-15);
    }
}

#[test]
fn with_three_frames_of_latency_no_stale_frame_is_kept() {
    let mut cam = small_camera(|p| p.latency_frames = 3);
    let truth = cam.truth();
    let shots = run(&mut cam, &paper(), 3, 0.0, None).unwrap();
    assert_eq!(shots.len(), 1 + 1 + 1 + 3 + 5 + 10, "stacked frames for the long stops");
    assert_no_stale(&truth, &shots);
}

/// The paper's stops with `settle` profile frames on `cam`: the kept
/// frames, the camera time (the simulator's clock) and the physical minimum.
fn timed_run(cam: &mut SimCamera, settle: u32) -> (Vec<Shot>, f64, f64) {
    let r = cam.truth().sensor.response.clone();
    let lin = Linearizer::from_fn(8, move |y| r.inverse(y));
    let (shots, report) = run_reported(cam, &paper(), settle, 0.0, Some(&lin)).unwrap();
    (shots, cam.clock().as_secs_f64(), report.physical_min.as_secs_f64())
}

#[test]
fn the_pipelined_bracket_takes_at_most_1_2x_its_physical_minimum() {
    // 2 queued buffers and 3 frames of latency, the profile right: each
    // stop's exposure is written while the one before is still coming.
    let mut cam = small_camera(|p| p.latency_frames = 3);
    let truth = cam.truth();
    let (shots, camera_s, min_s) = timed_run(&mut cam, 3);
    assert_eq!(shots.len(), 21);
    assert_no_stale(&truth, &shots);
    assert!(
        camera_s <= 1.2 * min_s,
        "camera time {camera_s:.3} s against a minimum of {min_s:.3} s"
    );
}

#[test]
fn an_overestimated_settle_count_falls_back_stop_by_stop_and_keeps_no_stale_frame() {
    // The profile says 5 frames; the camera takes 3. The pipeline's first
    // stop then sees the next exposure arrive early, fails its check, and
    // the bracket goes on stop by stop.
    let mut cam = small_camera(|p| p.latency_frames = 3);
    let truth = cam.truth();
    let (shots, camera_s, min_s) = timed_run(&mut cam, 5);
    assert_eq!(shots.len(), 21);
    assert_no_stale(&truth, &shots);
    assert!(camera_s > 1.2 * min_s, "the fallback is the slow path: {camera_s:.3} s");
}

#[test]
fn frames_dropped_inside_a_pipelined_stop_are_shot_again() {
    // Every 7th frame lost: the 1/30 s stop's window comes up short and the
    // stop is shot on its own. Every 40th: frame 40 falls inside the 2 s
    // stack after its window passed, and the rest of the stack is shot on
    // its own, numbered on from where it stopped.
    for every in [7, 40] {
        let mut cam = small_camera(|p| {
            p.latency_frames = 3;
            p.faults.drop_every = every;
        });
        let truth = cam.truth();
        let (shots, _, _) = timed_run(&mut cam, 3);
        assert_no_stale(&truth, &shots);
        let per_stop: Vec<usize> = (0..6).map(|s| shots.iter().filter(|x| x.stop == s).count()).collect();
        assert_eq!(per_stop, vec![1, 1, 1, 3, 5, 10], "drop every {every}");
    }
}

#[test]
fn an_underestimated_settle_count_is_caught_and_retried() {
    let mut cam = small_camera(|p| p.latency_frames = 3);
    let truth = cam.truth();
    let r = truth.sensor.response.clone();
    let lin = Linearizer::from_fn(8, move |y| r.inverse(y));
    // The profile claims 0 settle frames: the checks must notice and retry.
    let shots = run(&mut cam, &paper(), 0, 0.0, Some(&lin)).unwrap();
    assert_no_stale(&truth, &shots);
}

#[test]
fn stacked_stops_are_frames_at_the_maximum_from_the_same_camera() {
    let mut cam = small_camera(|_| {});
    let truth = cam.truth();
    let stops = [RequestedStop {
        exposure: Duration::from_secs(2),
        od: 0.0,
    }];
    let shots = run(&mut cam, &stops, 3, 0.0, None).unwrap();
    assert_eq!(shots.len(), 10);
    let total: Duration = shots.iter().map(|s| truth.frame(s.seq).unwrap().exposure).sum();
    assert!((total.as_secs_f64() - 2.0).abs() < 1e-9, "{total:?}");
    let mut seqs: Vec<u64> = shots.iter().map(|s| s.seq).collect();
    seqs.dedup();
    assert_eq!(seqs.len(), 10, "ten distinct frames");
}

#[test]
fn flicker_does_not_defeat_the_settle_check() {
    let mut cam = small_camera(|p| {
        p.flicker.mains_hz = 50.0;
        p.flicker.depth = 0.3;
    });
    let truth = cam.truth();
    let shots = run(&mut cam, &paper(), 3, 50.0, None).unwrap();
    assert_no_stale(&truth, &shots);
}

#[test]
fn a_stuck_exposure_control_is_caught_by_the_brightness_check() {
    let mut cam = small_camera(|p| p.faults.stuck_exposure_after_sets = Some(2));
    let err = run(&mut cam, &paper(), 3, 0.0, None)
        .err()
        .expect("stuck control must fail the bracket");
    let msg = err.to_string();
    assert!(matches!(err, Error::NotSettled { .. }), "{msg}");
    assert!(msg.contains("stuck") && msg.contains("measure-latency"), "{msg}");
}

#[test]
fn nd_stop_records_its_transmission_and_unclips_the_sun() {
    let mut cam = small_camera(|_| {});
    let truth = cam.truth();
    let stops = [
        RequestedStop {
            exposure: Duration::from_millis(5),
            od: 0.0,
        },
        RequestedStop {
            exposure: Duration::from_millis(5),
            od: 3.0,
        },
    ];
    let shots = run(&mut cam, &stops, 3, 0.0, None).unwrap();
    assert_no_stale(&truth, &shots);
    let nd = shots.iter().find(|s| s.transmission < 0.5).expect("ND frame");
    let clear = shots.iter().find(|s| s.transmission == 1.0).expect("clear frame");
    assert!((nd.transmission - 1e-3).abs() < 1e-12);
    assert!(clear.clipped > 0.0, "the sun and windows clip at 1/200 s");
    assert_eq!(nd.clipped, 0.0, "ND 3.0 at 1/200 s resolves the sun");
}

#[test]
fn disconnect_mid_bracket_is_a_camera_error() {
    let mut cam = small_camera(|p| p.faults.disconnect_after_frames = Some(20));
    let err = run(&mut cam, &paper(), 3, 0.0, None).err().expect("must fail");
    assert!(
        matches!(err, Error::Camera(lightprobe::CameraError::Disconnected { .. })),
        "{err}"
    );
}

fn auto(cam: &mut SimCamera, lim: &AutoLimits) -> lightprobe::bracket::auto::AutoOutcome {
    let truth = cam.truth();
    let opts = ExecOptions {
        settle_frames: 3,
        window: 3,
        check: SettleCheck {
            mains_hz: 0.0,
            linearizer: None,
        },
        roi: roi(&truth),
        clip: lim.clip_level,
        dark: lim.noise_floor,
        cancel: None,
    };
    auto_plan(cam, &opts, lim, "the ball").unwrap()
}

#[test]
fn auto_adds_nd_for_the_sun_and_drops_redundant_stops() {
    let mut cam = small_camera(|_| {});
    let lim = AutoLimits {
        nd_od: Some(3.0),
        ..AutoLimits::default()
    };
    let out = auto(&mut cam, &lim);
    assert!(
        out.stops.iter().any(|s| s.od == 3.0),
        "the sun needs ND: {:?}",
        out.decisions
    );
    assert!(out.warnings.iter().all(|w| !w.contains("clip")), "{:?}", out.warnings);
    assert!(out.stops.len() as u32 <= lim.max_stops);
    assert!(
        out.decisions.iter().any(|d| d.starts_with("dropped")),
        "{:?}",
        out.decisions
    );
    // The plan is ordered by effective exposure and spans what it metered.
    let eff: Vec<f64> = out
        .stops
        .iter()
        .map(|s| s.exposure.as_secs_f64() * 10f64.powf(-s.od))
        .collect();
    assert!(eff.windows(2).all(|w| w[0] < w[1]), "{eff:?}");
}

#[test]
fn auto_without_nd_reports_what_still_clips() {
    let mut cam = small_camera(|_| {});
    let out = auto(&mut cam, &AutoLimits::default());
    assert!(
        out.warnings.iter().any(|w| w.contains("still clip")),
        "{:?}",
        out.warnings
    );
    assert!(
        out.decisions.iter().any(|d| d.contains("1/10000 s")),
        "metering went down to the minimum: {:?}",
        out.decisions
    );
    // Stops are dropped only when they add nothing: the clipped minimum adds
    // no unclipped sample, so it may go; nothing with unique samples does.
    for d in out.decisions.iter().filter(|d| d.starts_with("dropped")) {
        assert!(d.contains(": 0 samples"), "{d}");
    }
    assert!(out.stops.len() >= 2, "{:?}", out.stops);
}

#[test]
fn auto_respects_max_stops_and_the_time_budget() {
    let mut cam = small_camera(|_| {});
    let lim = AutoLimits {
        max_stops: 2,
        time_budget_s: 0.5,
        nd_od: Some(3.0),
        ..AutoLimits::default()
    };
    let out = auto(&mut cam, &lim);
    assert!(out.stops.len() <= 2, "{:?}", out.stops);
    let total: f64 = out.stops.iter().map(|s| s.exposure.as_secs_f64()).sum();
    assert!(total <= 0.5 + 1e-9, "{total}");
}

#[test]
fn measure_latency_finds_the_simulated_latency() {
    for latency in [2u64, 5] {
        let mut cam = small_camera(|p| p.latency_frames = latency);
        let t = cam.truth();
        let r = measure_latency(&mut cam, roi(&t), 4).unwrap();
        assert_eq!(r.settle_frames as u64, latency, "{r:?}");
        assert!(r.per_trial.iter().all(|&n| n as u64 == latency), "{r:?}");
    }
}

#[test]
fn a_small_exposure_step_with_no_response_still_never_keeps_a_stale_frame() {
    // 1/6 s → 1/5 s is a 1.2× step; with 0 settle frames and no response
    // curve only the direction check can see the stale frames.
    let mut cam = small_camera(|p| p.latency_frames = 3);
    let truth = cam.truth();
    let stops = [
        RequestedStop {
            exposure: Duration::from_micros(166_700),
            od: 0.0,
        },
        RequestedStop {
            exposure: Duration::from_millis(200),
            od: 0.0,
        },
    ];
    let shots = run(&mut cam, &stops, 0, 0.0, None).unwrap();
    assert_no_stale(&truth, &shots);
}

#[test]
fn the_simulated_dslr_removes_its_folder_when_closed() {
    use lightprobe::capture::open_camera;
    // A seed no other test uses, so that the folder names are this test's own.
    let cfg = crate::common::small_config("[sim]\nprofile = \"dslr\"\nseed = 917263\n");
    let ours = || -> Vec<std::path::PathBuf> {
        let prefix = format!("lightprobe-sim-dslr-{}-917263-", std::process::id());
        std::fs::read_dir(std::env::temp_dir())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .map(|e| e.path())
            .collect()
    };
    let opened = open_camera(&cfg).unwrap();
    assert_eq!(ours().len(), 1, "one watched folder while the camera is open");
    drop(opened);
    assert!(ours().is_empty(), "left behind: {:?}", ours());
}

#[test]
fn dslr_bracket_records_the_exif_exposure_not_the_plan() {
    use lightprobe::capture::open_camera;
    let dir = tempfile::tempdir().unwrap();
    let cfg = crate::common::small_config(
        "[sim]\nprofile = \"dslr\"\n[dslr]\nmode = \"bulb\"\nbulb_jitter_ms = 3.0\n[bracket]\nstops = [\"1/2\", \"1\", \"2\"]\n",
    );
    assert!(open_camera(&cfg).unwrap().camera.info().on_demand);
    let (s, truth) = crate::common::capture(&cfg, dir.path()).unwrap();
    let shots = truth.frames.lock().unwrap().clone();
    assert_eq!(s.manifest.frames.len(), 3);
    assert_eq!(shots.len(), 3, "one shot per frame, no settle frames on a DSLR");
    for (f, t) in s.manifest.frames.iter().zip(&shots) {
        let exif = f.reported_exposure_s.expect("EXIF exposure");
        assert!(
            (exif - t.exposure.as_secs_f64()).abs() < 1e-6,
            "EXIF {exif} vs body truth {:?}",
            t.exposure
        );
        assert_eq!(f.exposure_s, exif, "the manifest records the EXIF value");
    }
    assert!(
        s.manifest
            .frames
            .iter()
            .any(|f| (f.exposure_s - f.requested_exposure_s).abs() > 1e-5),
        "bulb jitter must show: {:?}",
        s.manifest
            .frames
            .iter()
            .map(|f| (f.requested_exposure_s, f.exposure_s))
            .collect::<Vec<_>>()
    );
}

#[test]
fn a_noisy_sensor_settles_at_the_papers_15x_step() {
    // 3000 e⁻ at full scale and 8 e⁻ read noise (a quarter of the default
    // well, twice its read noise), one frame per stop: the settle check's
    // brightness ratio at 1/30 → 1/2 s once read 12.4 for 15.0 and refused
    // every retry.
    let dir = tempfile::tempdir().unwrap();
    let text = include_str!("../../tools/bench/six-stops.toml")
        .replace("full_well_e = 12000", "full_well_e = 3000")
        .replace("read_noise_e = 4", "read_noise_e = 8")
        .replace("width = 1280", "width = 640")
        .replace("height = 960", "height = 480");
    let cfg = lightprobe::config::Config::parse(&text, std::path::Path::new("noisy.toml")).unwrap();
    let (s, truth) = crate::common::capture(&cfg, dir.path()).unwrap();
    assert_eq!(s.manifest.frames.len(), 6);
    for f in &s.manifest.frames {
        let t = truth.frame(f.seq).expect("frame in truth log");
        assert!(
            (t.exposure.as_secs_f64() - f.exposure_s).abs() < 1e-9,
            "stop {}: frame {} kept with exposure {:?}, recorded {}",
            f.stop_label,
            f.seq,
            t.exposure,
            f.exposure_s
        );
    }
}
