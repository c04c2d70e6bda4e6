//! The GPU HMD against its CPU reference (`SimHmd::codes`), on lavapipe.

use std::sync::{Arc, OnceLock};
use std::time::Duration;

use super::*;
use crate::camera::sim::hmd::{Motion, SimHmd, SimHmdParams};
use crate::camera::sim::SimParams;
use crate::camera::video::{Clock, VideoSource};
use crate::envmap::ProceduralSky;
use crate::error::CameraError;

/// One device for every test here.
fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| Gpu::headless().expect("a Vulkan adapter (lavapipe: mesa-vulkan-drivers)"))
}

/// The default sky as a lat-long map, so that the CPU reference samples
/// the very texels the GPU does.
fn sky_map() -> Arc<Environment> {
    static MAP: OnceLock<Arc<Environment>> = OnceLock::new();
    MAP.get_or_init(|| {
        let sky = Environment::Procedural(ProceduralSky::default());
        Arc::new(Environment::LatLong(sky.to_latlong(1024, 512, 2)))
    })
    .clone()
}

use crate::camera::sim::hmd::test_marker as texture;

/// `SimHmdParams::default()` moving by `motion` in the default scene with
/// the default marker (configs/sim.toml's: turned −60°).
fn sim_with(motion: Motion, env: Arc<Environment>, params: SimHmdParams) -> SimHmd {
    let mut scene = SimParams {
        marker: Some(Default::default()),
        ..Default::default()
    };
    if let Some(m) = scene.marker.as_mut() {
        m.turn_deg = [-60.0, 0.0];
    }
    let mut p = params;
    p.head.motion = motion;
    SimHmd::new(p, &scene, env, Some(texture(0.1))).unwrap()
}

fn sim(motion: Motion) -> SimHmd {
    sim_with(motion, sky_map(), SimHmdParams::default())
}

fn sway() -> Motion {
    Motion::Sway {
        yaw_deg: 12.0,
        pitch_deg: 5.0,
        period_s: 2.0,
        shift_m: [0.02, 0.01, 0.0],
    }
}

/// Pixels (any channel) more than 1 code apart, and the largest gap.
fn mismatch(gpu: &[u16], cpu: &[u16]) -> (usize, u16) {
    let mut over = 0;
    let mut max = 0;
    for (g, c) in gpu.chunks_exact(3).zip(cpu.chunks_exact(3)) {
        let d = (0..3).map(|k| g[k].abs_diff(c[k])).max().unwrap_or(0);
        over += (d > 1) as usize;
        max = max.max(d);
    }
    (over, max)
}

#[test]
fn noise_free_codes_match_the_cpu_reference_but_for_silhouette_pixels() {
    // At rest, at a frame of a swaying head (0.45 s in: turned, pitched and
    // shifted), and at rest through a vignetting lens.
    let mut vignetted = SimHmdParams::default();
    vignetted.sensor.vignetting = 0.4;
    for (motion, seq, params) in [
        (Motion::Still, 0, SimHmdParams::default()),
        (sway(), 27, SimHmdParams::default()),
        (Motion::Still, 0, vignetted),
    ] {
        let sim = sim_with(motion, sky_map(), params);
        let hmd = GpuSimHmd::new(gpu(), sim.clone()).unwrap();
        let frame = hmd.render(seq, false).unwrap();
        for eye in EYES {
            let cpu = sim.codes(eye, seq, false);
            let (over, max) = mismatch(&frame[eye].codes, &cpu);
            let n = cpu.len() / 3;
            let v = sim.params.sensor.vignetting;
            println!("seq {seq} eye {eye} vignetting {v}: {over} of {n} pixels over 1 code apart, max {max}");
            // Measured on lavapipe: none (max 1 code, from f32 rounding at
            // ADC steps); bound at 0.05% for silhouettes, where f32 and f64
            // may put a subsample on either side of an edge.
            assert!(
                over * 2000 <= n,
                "seq {seq} eye {eye}: {over} pixels differ by > 1 code (max {max})"
            );
        }
    }
}

#[test]
fn a_procedural_sky_matches_but_where_its_rasterised_edges_blur() {
    let sim = sim_with(
        Motion::Still,
        Arc::new(Environment::Procedural(ProceduralSky::default())),
        SimHmdParams::default(),
    );
    let hmd = GpuSimHmd::new(gpu(), sim.clone()).unwrap();
    assert_eq!(hmd.environment_size(), (PROCEDURAL_LATLONG.0, PROCEDURAL_LATLONG.1));
    let frame = hmd.render(0, false).unwrap();
    for eye in EYES {
        let cpu = sim.codes(eye, 0, false);
        let (over, max) = mismatch(&frame[eye].codes, &cpu);
        let n = cpu.len() / 3;
        println!("procedural, eye {eye}: {over} of {n} pixels over 1 code apart, max {max}");
        // Measured on lavapipe: 0.52% (the horizon's, the windows' and the
        // sun's edges, a texel wide in the map); bound at 1%.
        assert!(
            over * 100 <= n,
            "eye {eye}: {over} pixels differ by > 1 code (max {max})"
        );
    }
}

/// Mean, variance and the variance's standard error, √((m₄ − s⁴)/n).
fn moments(x: &[f64]) -> (f64, f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let m4 = x.iter().map(|v| (v - mean).powi(4)).sum::<f64>() / n;
    (mean, var, ((m4 - var * var) / n).max(0.0).sqrt())
}

#[test]
fn the_noise_has_the_cpu_samplers_mean_and_variance() {
    let seq = 3;
    let sim = sim(Motion::Still);
    let hmd = GpuSimHmd::new(gpu(), sim.clone()).unwrap();
    let noisy = hmd.render(seq, true).unwrap();
    let clean = hmd.render(seq, false).unwrap();
    assert_eq!(
        noisy,
        hmd.render(seq, true).unwrap(),
        "a frame is a function of (seed, seq)"
    );
    assert_ne!(noisy[0].codes, hmd.render(seq + 1, true).unwrap()[0].codes);
    // Noise minus noise-free code per sample, binned by the noise-free code.
    let bins = [(0u16, 40u16), (40, 100), (100, 160), (160, 256)];
    for eye in EYES {
        let (cpu_noisy, cpu_clean) = (sim.codes(eye, seq, true), sim.codes(eye, seq, false));
        let diffs = |noisy: &[u16], clean: &[u16], (lo, hi): (u16, u16)| -> Vec<f64> {
            noisy
                .iter()
                .zip(clean)
                .filter(|(_, &c)| (lo..hi).contains(&c))
                .map(|(&a, &b)| a as f64 - b as f64)
                .collect()
        };
        for bin in bins.iter().copied().chain([(0, 256)]) {
            let g = diffs(&noisy[eye].codes, &clean[eye].codes, bin);
            let c = diffs(&cpu_noisy, &cpu_clean, bin);
            if g.len() < 1000 || c.len() < 1000 {
                continue;
            }
            let ((gm, gv, gse), (cm, cv, cse)) = (moments(&g), moments(&c));
            // 5 standard errors of the difference of two independent
            // estimates (the samples are independent across pixels).
            let mean_tol = 5.0 * (gv / g.len() as f64 + cv / c.len() as f64).sqrt();
            let var_tol = 5.0 * (gse * gse + cse * cse).sqrt();
            println!(
                "eye {eye} codes {bin:?}: n {}/{}, mean {gm:.4} vs {cm:.4} (±{mean_tol:.4}), var {gv:.4} vs {cv:.4} (±{var_tol:.4})",
                g.len(),
                c.len()
            );
            assert!((gm - cm).abs() <= mean_tol, "eye {eye} {bin:?}: mean {gm} vs {cm}");
            assert!((gv - cv).abs() <= var_tol, "eye {eye} {bin:?}: variance {gv} vs {cv}");
        }
        // Neighbours' noise is uncorrelated (the hash has no visible
        // structure): lag-1 correlation along rows within 5/√n of 0.
        let d: Vec<f64> = noisy[eye]
            .codes
            .iter()
            .zip(&clean[eye].codes)
            .map(|(&a, &b)| a as f64 - b as f64)
            .collect();
        let (m, v, _) = moments(&d);
        let pairs: Vec<f64> = d.windows(4).map(|w| (w[0] - m) * (w[3] - m)).collect();
        let rho = pairs.iter().sum::<f64>() / pairs.len() as f64 / v;
        assert!(rho.abs() < 5.0 / (pairs.len() as f64).sqrt(), "lag-1 correlation {rho}");
    }
}

#[test]
fn frames_are_stamped_at_mid_exposure_and_move_the_virtual_clock() {
    let clock = Clock::new_virtual();
    let hmd = GpuSimHmd::new(gpu(), sim(Motion::Still)).unwrap();
    let mut src = SimHmdSource::new(hmd, clock.clone()).with_noise(false);
    assert_eq!(src.eyes(), 2);
    assert_eq!(src.size(), (320, 240));
    assert!(src.describe().contains(&gpu().name), "{}", src.describe());
    for k in 0..4u64 {
        let f = src.next_frame(Duration::from_millis(1)).unwrap().unwrap();
        assert_eq!(f.seq, k);
        // 60 fps, 8 ms: mid-exposure k/60 + 4 ms, the clock at k/60 + 8 ms.
        assert_eq!(f.captured, Duration::from_secs_f64(k as f64 / 60.0 + 0.004));
        assert_eq!(clock.now(), Duration::from_secs_f64(k as f64 / 60.0 + 0.008));
        assert_eq!(f.exposure, Duration::from_millis(8));
        assert_eq!(f.gain, 8.0);
        assert_eq!(f.eyes.len(), 2);
        assert_eq!(src.truth(k).t, src.sim().params.frame_time(k));
    }
    assert_eq!(src.dropped(), 0);
}

#[test]
fn a_monotonic_source_paces_in_real_time_and_drops_what_it_missed() {
    let hmd = GpuSimHmd::new(gpu(), sim(Motion::Still)).unwrap();
    let mut src = SimHmdSource::new(hmd, Clock::Monotonic).with_noise(false);
    let a = src.next_frame(Duration::from_secs(1)).unwrap().unwrap();
    assert!(
        Clock::Monotonic.now() >= a.captured + Duration::from_millis(4),
        "ready at its end of exposure"
    );
    let b = src.next_frame(Duration::from_secs(1)).unwrap().unwrap();
    assert!(b.seq > a.seq);
    assert_eq!(b.captured - a.captured, src.frame_time(b.seq) - src.frame_time(a.seq));
    // A reader 150 ms late (9 frame intervals) finds the newest frame.
    std::thread::sleep(Duration::from_millis(150));
    let c = src.next_frame(Duration::from_secs(1)).unwrap().unwrap();
    assert!(c.seq >= b.seq + 8, "{} after {}", c.seq, b.seq);
    assert_eq!(src.dropped(), c.seq - b.seq - 1 + (b.seq - a.seq - 1));
    // A stalled camera: nothing within the timeout, which was waited.
    let hmd = GpuSimHmd::new(gpu(), sim(Motion::Still)).unwrap();
    let mut src = SimHmdSource::new(hmd, Clock::Monotonic).with_stall(0..1_000_000);
    let t = std::time::Instant::now();
    assert!(src.next_frame(Duration::from_millis(30)).unwrap().is_none());
    assert!(t.elapsed() >= Duration::from_millis(30));
}

#[test]
fn a_stall_times_out_then_resumes_and_a_disconnect_errors_then_recovers() {
    let clock = Clock::new_virtual();
    let hmd = GpuSimHmd::new(gpu(), sim(Motion::Still)).unwrap();
    let mut src = SimHmdSource::new(hmd, clock.clone())
        .with_noise(false)
        .with_stall(2..5)
        .with_disconnect(7..9);
    let timeout = Duration::from_millis(10);
    let mut log = Vec::new();
    for _ in 0..20 {
        let before = clock.now();
        match src.next_frame(timeout) {
            Ok(Some(f)) => log.push(format!("{}", f.seq)),
            Ok(None) => {
                // The loop waited its timeout on the clock.
                assert_eq!(clock.now(), before + timeout);
                log.push("-".into());
            }
            Err(CameraError::Disconnected { .. }) => log.push("x".into()),
            Err(e) => panic!("{e}"),
        }
        if log.len() >= 14 {
            break;
        }
    }
    // Frames 0 and 1 (the clock at 24.7 ms); 2–4 never come: timeouts until
    // frame 5's exposure ends within one (91.3 ms, after 6 waits of 10 ms);
    // two slots of errors; then frames again.
    assert_eq!(log.join(" "), "0 1 - - - - - - 5 6 x x 9 10", "{log:?}");
}

#[test]
fn a_moving_head_changes_the_frame_and_a_still_one_does_not() {
    let still = GpuSimHmd::new(gpu(), sim(Motion::Still)).unwrap();
    assert_eq!(still.render(0, false).unwrap(), still.render(9, false).unwrap());
    let pan = GpuSimHmd::new(
        gpu(),
        sim(Motion::Pan {
            deg_per_s: 20.0,
            start_deg: 0.0,
        }),
    )
    .unwrap();
    let (a, b) = (pan.render(0, false).unwrap(), pan.render(9, false).unwrap());
    for eye in EYES {
        let changed = a[eye]
            .codes
            .chunks_exact(3)
            .zip(b[eye].codes.chunks_exact(3))
            .filter(|(p, q)| p != q)
            .count();
        // 3° of pan, 13 px at f = 260: the marker's and the ball's edges move.
        assert!(changed > 1000, "eye {eye}: {changed} pixels changed");
    }
}

#[test]
fn a_malformed_environment_is_a_typed_error() {
    let bad = Arc::new(Environment::LatLong(crate::envmap::LatLongMap::new(
        8,
        4,
        vec![[1.0; 3]; 5],
    )));
    let mut sim = sim(Motion::Still);
    sim.environment = bad;
    let e = GpuSimHmd::new(gpu(), sim).err().expect("an error");
    assert!(matches!(e, Error::Invalid { .. }), "{e}");
}

#[test]
fn the_source_is_send() {
    fn send<T: Send>(_: &T) {}
    let hmd = GpuSimHmd::new(gpu(), sim(Motion::Still)).unwrap();
    let src = SimHmdSource::new(hmd, Clock::new_virtual());
    send(&src);
    let handle = std::thread::spawn(move || {
        let mut src = src;
        src.next_frame(Duration::ZERO).map(|f| f.map(|f| f.seq))
    });
    assert_eq!(handle.join().unwrap().unwrap(), Some(0));
}

/// The lavapipe frame times of the reply (not a timed test): run with
/// `cargo test --lib simhmd::tests::frame_times -- --ignored --nocapture`.
#[test]
#[ignore]
fn frame_times() {
    for (w, h, f) in [(320u32, 240u32, 262.0), (1280, 720, 1048.0)] {
        let mut p = SimHmdParams {
            width: w,
            height: h,
            ..Default::default()
        };
        for lens in [&mut p.left, &mut p.right] {
            lens.fx = f;
            lens.fy = f;
            lens.cx = None;
            lens.cy = None;
        }
        let hmd = GpuSimHmd::new(gpu(), sim_with(Motion::Still, sky_map(), p)).unwrap();
        hmd.render(0, true).unwrap();
        let n = 10;
        let t = std::time::Instant::now();
        for k in 0..n {
            hmd.render(k, true).unwrap();
        }
        let ms = t.elapsed().as_secs_f64() * 1e3 / n as f64;
        println!("2×{w}×{h} on {}: {ms:.1} ms a frame (render + read-back)", gpu().name);
    }
}
