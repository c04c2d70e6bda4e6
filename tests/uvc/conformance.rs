//! One conformance check for a streaming camera, run against the
//! in-process simulator (`SimCamera`) and against `lightprobe sim-uvc`
//! through the real `uvcvideo` driver (`V4l2Camera` on its node): control
//! ranges and rounding, what a write returns, how many frames an exposure
//! change takes to land, and frame timestamps. `truth(seq)` is the
//! simulator's record of frame `seq`, for scoring only.

use std::time::Duration;

use lightprobe::camera::Camera;
use lightprobe::error::CameraError;

/// The simulator's record of one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Truth {
    /// The exposure it had.
    pub exposure: Duration,
    /// When the camera stamped it, on any clock (only differences count):
    /// the start of its exposure in process; the moment its first payload
    /// left through USB/IP.
    pub at: Duration,
}

/// What one run measured.
#[derive(Debug)]
pub struct Conformance {
    /// Frames after a drain that still had the old exposure, per trial.
    pub stale: Vec<usize>,
    /// Mean frame interval at a short exposure.
    pub interval: Duration,
    /// Mean frame interval at the longest exposure.
    pub long_interval: Duration,
    /// The largest difference between a timestamp interval and the true
    /// interval.
    pub stamp_error: Duration,
}

const MS: fn(f64) -> Duration = |ms| Duration::from_secs_f64(ms / 1e3);

/// Runs the check; panics with what differed. `latency` is the sensor's
/// exposure latency in frames (the profile's), `interval` the nominal
/// frame interval, `slack` how far a timestamp interval may be from the
/// true one.
pub fn check(
    cam: &mut dyn Camera,
    truth: &dyn Fn(u64) -> Option<Truth>,
    latency: usize,
    interval: Duration,
    slack: Duration,
) -> Conformance {
    let lim = cam.info().limits.clone();
    println!("limits: {lim:?}");
    // Ranges: the C920-like profile, 100 µs steps.
    assert_eq!(lim.exposure_step, Duration::from_micros(100));
    assert_eq!(
        lim.exposure_max,
        Duration::from_micros(204_700),
        "2047 units, dynamic frame rate on"
    );
    assert!(lim.exposure_min <= Duration::from_micros(300), "{:?}", lim.exposure_min);
    assert_eq!((lim.gain_min, lim.gain_max), (1.0, 8.0));
    assert_eq!(lim.frame_interval, interval);

    // Rounding: to the nearest 100 µs, as the device is given it.
    assert_eq!(cam.set_exposure(MS(12.34)).unwrap(), MS(12.3));
    assert_eq!(cam.set_exposure(MS(12.36)).unwrap(), MS(12.4));
    assert_eq!(cam.set_gain(2.03).unwrap(), 2.0, "gain in 1/16 steps");
    assert_eq!(cam.set_gain(1.0).unwrap(), 1.0);
    // Out of range: an error, and the camera is still usable.
    for bad in [MS(300.0), Duration::ZERO] {
        match cam.set_exposure(bad) {
            Err(CameraError::ControlOutOfRange { .. }) => {}
            other => panic!("exposure {bad:?}: {other:?}"),
        }
    }
    assert!(matches!(cam.set_gain(9.0), Err(CameraError::ControlOutOfRange { .. })));

    // Latency: the frames after a drain that predate the write. The first
    // write comes before the stream starts: its first frame has it.
    let mut stale = Vec::new();
    for (i, ms) in [2.0, 8.0, 4.0, 16.0].into_iter().enumerate() {
        let want = cam.set_exposure(MS(ms)).unwrap();
        cam.drain().unwrap();
        let mut n = 0;
        let mut seen = Vec::new();
        loop {
            let f = cam.next_frame().unwrap();
            let had = truth(f.seq)
                .unwrap_or_else(|| panic!("no record of frame {}", f.seq))
                .exposure;
            seen.push((f.seq, had));
            if had == want {
                break;
            }
            n += 1;
            assert!(n <= latency + 6, "trial {i}: {want:?} never landed: {seen:?}");
        }
        // Once landed it stays.
        for _ in 0..2 {
            let f = cam.next_frame().unwrap();
            assert_eq!(
                truth(f.seq).map(|t| t.exposure),
                Some(want),
                "frame {} after the change landed",
                f.seq
            );
        }
        println!("trial {i}: {want:?} landed after {n} stale frames ({seen:?})");
        stale.push(n);
    }

    assert_eq!(stale[0], 0, "written before the stream started: {stale:?}");
    assert!(
        stale[1..].iter().all(|&n| n == latency),
        "{stale:?} after a drain, latency {latency}"
    );

    // Timestamps: increasing, spaced as the camera really spaced the frames
    // (its record), never closer than the frame interval, or the exposure
    // where that is longer (dynamic frame rate).
    let mut stamp_error = Duration::ZERO;
    let mut spacing = |cam: &mut dyn Camera, exposure: Duration| {
        cam.set_exposure(exposure).unwrap();
        cam.drain().unwrap();
        cam.skip_frames(latency + 2).unwrap();
        let frames: Vec<_> = (0..6).map(|_| cam.next_frame().unwrap()).collect();
        for w in frames.windows(2) {
            assert!(w[1].timestamp > w[0].timestamp, "timestamps go forward: {:?}", w);
            assert_eq!(w[1].seq, w[0].seq + 1, "no frame lost");
            let (a, b) = (truth(w[0].seq).unwrap(), truth(w[1].seq).unwrap());
            let (stamped, real) = (w[1].timestamp - w[0].timestamp, b.at - a.at);
            stamp_error = stamp_error.max(stamped.abs_diff(real));
            assert!(
                stamped.abs_diff(real) <= slack,
                "frames {} → {}: stamped {stamped:?} apart, really {real:?}",
                w[0].seq,
                w[1].seq
            );
            let floor = interval.max(exposure);
            assert!(real + slack >= floor, "frames {real:?} apart, faster than {floor:?}");
        }
        (frames[5].timestamp - frames[0].timestamp) / 5
    };
    let short = spacing(cam, MS(5.0));
    let long = spacing(cam, lim.exposure_max);
    println!(
        "mean frame interval: {short:?} at 5 ms, {long:?} at {:?}",
        lim.exposure_max
    );
    Conformance {
        stale,
        interval: short,
        long_interval: long,
        stamp_error,
    }
}
