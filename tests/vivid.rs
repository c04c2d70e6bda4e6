//! The V4L2 backend ([`V4l2Camera`]) against the real `vivid` kernel driver
//! (Linux's virtual video test driver).
//!
//! Every test is ignored on the host, which has no vivid: `tools/vivid-test`
//! boots Debian's kernel in a QEMU VM, loads vivid (one webcam capture node,
//! `/dev/video0`) and runs this binary there with `--ignored --test-threads=1`.
//! `LIGHTPROBE_VIVID_DEVICE` names another node.
//!
//! What vivid does (Linux 6.1): a 640×480 YUYV webcam at 5 fps showing 75 %
//! colour bars with a text overlay that counts frames. `brightness`
//! (0..=255, default 128) shifts the pixels; `gain` (0..=255, default 100)
//! changes no pixel and is volatile while `gain_automatic` is on (writes are
//! then ignored). It has no exposure control. Its buffer timestamps are
//! nominal: stream start + sequence × frame period, plus 0.9 of a period for
//! its default "end of frame" source, so a stamp can run up to 0.9 of a
//! frame ahead of the moment the buffer is dequeued.
//!
//! The live video source ([`V4l2Video`]) is tested here too: mono, and
//! vivid's frame split side by side.

use std::path::PathBuf;
use std::time::Duration;

use lightprobe::camera::v4l2::{PixelFormat, V4l2Camera, V4l2Options, V4l2Video, V4l2VideoConfig};
use lightprobe::camera::video::{mid_exposure, monotonic_now, EyeImage, StampOrigin, VideoFrame, VideoSource};
use lightprobe::camera::Camera;
use lightprobe::error::CameraError;
use lightprobe::image::Frame;

/// Frames discarded after a control write and a [`Camera::drain`]: the frame
/// being rendered when the write came may still show the old value.
/// [`level_at`] checks that two settled frames agree, so too few would fail.
const SETTLE_FRAMES: usize = 3;

fn device() -> PathBuf {
    std::env::var_os("LIGHTPROBE_VIVID_DEVICE").map_or_else(|| PathBuf::from("/dev/video0"), PathBuf::from)
}

/// Opens vivid at 640×480 (one of its webcam sizes), 4 buffers.
fn open() -> V4l2Camera {
    let opts = V4l2Options::new(device());
    assert_eq!((opts.width, opts.height, opts.buffer_count), (640, 480, 4));
    V4l2Camera::open(opts).unwrap_or_else(|e| panic!("open {}: {e}", device().display()))
}

/// Mean sample value over all pixels and channels.
fn mean(frame: &Frame) -> f64 {
    frame.pixels.iter().map(|&p| f64::from(p)).sum::<f64>() / frame.pixels.len() as f64
}

/// Writes `brightness`, discards the frames that may predate the write, and
/// returns the mean level of the next two frames.
fn level_at(cam: &mut V4l2Camera, brightness: i64) -> f64 {
    let applied = cam.set_raw_control("brightness", brightness).expect("set brightness");
    assert_eq!(applied, brightness, "brightness reads back what was written");
    cam.drain().expect("drain");
    cam.skip_frames(SETTLE_FRAMES).expect("settle frames");
    let a = mean(&cam.next_frame().expect("frame"));
    let b = mean(&cam.next_frame().expect("frame"));
    assert!(
        (a - b).abs() < 2.0,
        "brightness {brightness}: two settled frames differ: {a:.2} vs {b:.2}"
    );
    println!("brightness {brightness}: mean level {a:.2}, {b:.2}");
    (a + b) / 2.0
}

#[test]
#[ignore = "needs the vivid driver: tools/vivid-test runs it in a VM"]
fn captures_mmap_frames_with_size_sequence_and_timestamps() {
    let mut cam = open();
    let info = cam.info().clone();
    println!("opened {} ({}): {info:?}", cam.device_node().display(), info.model);
    assert_eq!(info.backend, "v4l2");
    assert_eq!(info.id, device().display().to_string());
    assert!(info.model.contains("vivid"), "card name {:?}", info.model);
    assert_eq!((info.width, info.height, info.bit_depth), (640, 480, 8));
    assert_eq!(cam.pixel_format(), PixelFormat::Yuyv);
    assert!(!info.on_demand);
    // No exposure control: the exposure is fixed at the frame interval.
    let interval = info.limits.frame_interval;
    assert!(
        interval > Duration::ZERO && interval <= Duration::from_secs(1),
        "{interval:?}"
    );
    assert_eq!(info.limits.exposure_max, info.limits.exposure_min);

    let frames: Vec<Frame> = (0..8).map(|_| cam.next_frame().expect("frame")).collect();
    for f in &frames {
        assert_eq!((f.width, f.height, f.bit_depth), (info.width, info.height, 8));
        assert_eq!(f.pixels.len(), 3 * 640 * 480);
        assert!(f.reported.is_none());
        // Colour bars (flat: a few distinct values): dark and bright samples,
        // and every channel varies across the frame.
        let (lo, hi) = (f.pixels.iter().min().unwrap(), f.pixels.iter().max().unwrap());
        assert!(hi - lo > 100, "frame {}: samples only span {lo}..={hi}", f.seq);
        for c in 0..3 {
            let first = f.at(0, 0, c);
            let varies = (0..f.height).any(|y| (0..f.width).any(|x| f.at(x, y, c) != first));
            assert!(varies, "frame {}: channel {c} is constant {first}", f.seq);
        }
    }
    let mut values = frames[0].pixels.clone();
    values.sort_unstable();
    values.dedup();
    println!("sample values in the first frame: {values:?}");
    assert_eq!(
        frames[0].timestamp,
        Duration::ZERO,
        "timestamps count from the first frame"
    );
    for w in frames.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        println!("seq {} at {:?}", b.seq, b.timestamp);
        assert!(b.seq > a.seq, "sequence {} after {}", b.seq, a.seq);
        assert!(
            b.timestamp > a.timestamp,
            "timestamp {:?} after {:?}",
            b.timestamp,
            a.timestamp
        );
    }
    // The driver's timestamps advance by one frame interval per sequence number,
    // on average (single frames jitter when the emulator is slow).
    let (first, last) = (&frames[0], &frames[frames.len() - 1]);
    let per_frame = (last.timestamp - first.timestamp) / u32::try_from(last.seq - first.seq).unwrap();
    assert!(
        per_frame > interval * 2 / 3 && per_frame < interval * 3 / 2,
        "{per_frame:?} per frame, interval {interval:?}"
    );
    // The text overlay counts frames: the content changes from frame to frame.
    let changed = frames[0]
        .pixels
        .iter()
        .zip(&frames[1].pixels)
        .filter(|(a, b)| a != b)
        .count();
    println!("{changed} samples changed from the first frame to the second");
    assert!(
        frames.windows(2).any(|w| w[0].pixels != w[1].pixels),
        "all frames are identical"
    );
    println!("dropped frames: {}", cam.dropped_frames());
}

#[test]
#[ignore = "needs the vivid driver: tools/vivid-test runs it in a VM"]
fn frame_level_follows_brightness() {
    let mut cam = open();
    let desc = cam.control("brightness").expect("vivid has brightness").clone();
    println!(
        "brightness: {}..={} step {}, default {}",
        desc.min, desc.max, desc.step, desc.default
    );
    assert!(desc.max - desc.min >= 200, "{desc:?}");
    cam.next_frame().expect("first frame"); // starts the stream
                                            // Half-way from the default to either end: 64, 128, 191 on vivid.
    let (low, mid, high) = (
        (desc.min + desc.default) / 2,
        desc.default,
        (desc.default + desc.max) / 2,
    );
    let levels = [
        level_at(&mut cam, low),
        level_at(&mut cam, mid),
        level_at(&mut cam, high),
    ];
    // A quarter of the range moves the mean by tens of codes.
    assert!(levels[1] > levels[0] + 20.0, "brightness {low} → {mid}: {levels:.2?}");
    assert!(levels[2] > levels[1] + 20.0, "brightness {mid} → {high}: {levels:.2?}");
    // Back to the default: the level comes back too (no drift, no stale frames).
    let again = level_at(&mut cam, mid);
    assert!(
        (again - levels[1]).abs() < 2.0,
        "brightness {mid} again: {again:.2} vs {:.2}",
        levels[1]
    );
    assert_eq!(cam.set_raw_control("brightness", desc.default).unwrap(), desc.default);
}

#[test]
#[ignore = "needs the vivid driver: tools/vivid-test runs it in a VM"]
fn gain_reads_back_with_auto_gain_off() {
    let mut cam = open();
    // Opening puts gain in manual mode already.
    let auto = cam.control("gain_automatic").expect("vivid has gain_automatic");
    assert_eq!(auto.value, Some(0), "open leaves gain_automatic on: {auto:?}");
    assert_eq!(cam.set_raw_control("gain_automatic", 0).unwrap(), 0);
    let desc = cam.control("gain").expect("vivid has gain").clone();
    println!(
        "gain: {}..={} step {}, default {}",
        desc.min, desc.max, desc.step, desc.default
    );
    assert!(desc.max > desc.min, "{desc:?}");
    for v in [desc.min, desc.min + (desc.max - desc.min) / 3, desc.max, desc.default] {
        assert_eq!(cam.set_raw_control("gain", v).unwrap(), v, "gain {v} reads back");
        // A fresh read from the driver agrees with what the write returned.
        let fresh = cam.refresh_controls().unwrap();
        let gain = fresh.iter().find(|c| c.ctl_name == "gain").expect("gain after refresh");
        assert_eq!(gain.value, Some(v), "gain after refresh");
        assert_eq!(cam.control("gain").unwrap().value, Some(v));
        assert_eq!(cam.control("gain_automatic").unwrap().value, Some(0));
    }
    // The linear-gain setter: unity is the control's default (100 on vivid).
    let unity = desc.default as f64;
    let want = (desc.min + (desc.max - desc.min) / 2) as f64 / unity;
    let applied = cam.set_gain(want).unwrap();
    assert!(
        (applied - want).abs() < 0.5 / unity,
        "set_gain({want}) applied {applied}"
    );
    let raw = cam
        .refresh_controls()
        .unwrap()
        .iter()
        .find(|c| c.ctl_name == "gain")
        .unwrap()
        .value;
    assert_eq!(raw, Some((want * unity).round() as i64));
    // Streaming with manual gain works.
    let f = cam.next_frame().expect("frame");
    assert_eq!((f.width, f.height), (640, 480));
    assert_eq!(cam.set_raw_control("gain", desc.default).unwrap(), desc.default);
}

#[test]
#[ignore = "needs the vivid driver: tools/vivid-test runs it in a VM"]
fn bad_control_name_and_out_of_range_value_are_errors() {
    let mut cam = open();
    let before = cam.next_frame().expect("frame before the errors");

    match cam.set_raw_control("no_such_control", 1) {
        Err(CameraError::ControlMissing {
            camera,
            control,
            available,
        }) => {
            assert_eq!(camera, device().display().to_string());
            assert_eq!(control, "no_such_control");
            assert!(
                available.contains("brightness") && available.contains("gain"),
                "{available}"
            );
        }
        other => panic!("set_raw_control(no_such_control): {other:?}"),
    }

    let desc = cam.control("brightness").expect("vivid has brightness").clone();
    for bad in [desc.max + 1, desc.min - 1, i64::MAX] {
        let e = cam.set_raw_control("brightness", bad).expect_err("out of range");
        let text = e.to_string();
        match e {
            CameraError::ControlOutOfRange {
                control,
                value,
                min,
                max,
            } => {
                assert_eq!(control, "brightness");
                assert_eq!(value, bad.to_string());
                assert_eq!((min, max), (desc.min.to_string(), desc.max.to_string()));
                assert!(text.contains("brightness"), "{text}");
            }
            other => panic!("brightness = {bad}: {other:?}"),
        }
    }
    // Nothing was written: the driver still holds the old value.
    let now = cam
        .refresh_controls()
        .unwrap()
        .iter()
        .find(|c| c.ctl_name == "brightness")
        .cloned();
    assert_eq!(
        now.and_then(|c| c.value),
        desc.value,
        "brightness after the refused writes"
    );

    // The camera still works: frames keep coming, in order, and writes succeed.
    let after = cam.next_frame().expect("frame after the errors");
    assert!(after.seq > before.seq && after.timestamp > before.timestamp);
    assert_eq!(
        (after.width, after.height, after.pixels.len()),
        (640, 480, 3 * 640 * 480)
    );
    assert_eq!(cam.set_raw_control("brightness", desc.default).unwrap(), desc.default);
    assert!(cam.next_frame().is_ok());
}

/// The live source on vivid: YUYV 640×480 at 30 fps, 10 ms nominal exposure.
fn open_video(side_by_side: bool) -> V4l2Video {
    let mut cfg = V4l2VideoConfig::mono(device(), 10.0);
    cfg.side_by_side = side_by_side;
    assert_eq!(
        (cfg.format, cfg.width, cfg.height, cfg.fps),
        (PixelFormat::Yuyv, 640, 480, 30)
    );
    V4l2Video::open(&cfg).unwrap_or_else(|e| panic!("open {} for video: {e}", device().display()))
}

/// `n` frames, each within 5 s (TCG is slow to start a stream).
fn stream(video: &mut V4l2Video, n: usize) -> Vec<(VideoFrame, lightprobe::camera::v4l2::BufferStamp)> {
    (0..n)
        .map(|i| {
            let f = video
                .next_frame(Duration::from_secs(5))
                .unwrap_or_else(|e| panic!("frame {i}: {e}"))
                .unwrap_or_else(|| panic!("frame {i}: none within 5 s"));
            let now = monotonic_now();
            let b = video.last_buffers()[0];
            assert!(b.dequeued <= now, "dequeued {:?} after now {now:?}", b.dequeued);
            (f, b)
        })
        .collect()
}

/// Mean grey level of an eye.
fn grey_mean(eye: &EyeImage) -> f64 {
    let g = eye.grey8();
    g.pixels.iter().map(|&p| f64::from(p)).sum::<f64>() / g.pixels.len() as f64
}

fn assert_not_constant(eye: &EyeImage, what: &str) {
    let (lo, hi) = (eye.codes.iter().min().unwrap(), eye.codes.iter().max().unwrap());
    assert!(hi - lo > 100, "{what}: codes only span {lo}..={hi}");
}

#[test]
#[ignore = "needs the vivid driver: tools/vivid-test runs it in a VM"]
fn live_video_gives_decoded_frames_stamped_at_mid_exposure() {
    let mut video = open_video(false);
    let what = video.describe();
    println!("live video: {what}");
    assert!(
        what.contains("exposure not lockable"),
        "vivid has no exposure control: {what}"
    );
    assert!(what.contains("YUYV 640×480"), "{what}");
    assert_eq!((video.eyes(), video.size()), (1, (640, 480)));
    let exposure = video.exposure();
    assert_eq!(exposure, Duration::from_millis(10), "the configured exposure, nominal");
    // vivid's nearest rate to 30 fps at 640×480 is 25 fps.
    let interval = video.frame_interval();
    println!("frame interval {interval:?}");
    assert!(
        interval >= Duration::from_secs(1) / 30 && interval <= Duration::from_secs(1) / 25,
        "{interval:?}"
    );

    let frames = stream(&mut video, 30);
    for (f, b) in &frames {
        assert_eq!(f.eyes.len(), 1);
        let eye = &f.eyes[0];
        assert_eq!((eye.width, eye.height, eye.bit_depth), (640, 480, 8));
        assert_eq!(eye.codes.len(), 3 * 640 * 480);
        assert_not_constant(eye, &format!("frame {}", f.seq));
        assert_eq!((f.exposure, f.gain > 0.0), (exposure, true));
        // The stamp is the buffer's, on CLOCK_MONOTONIC, converted from its
        // origin (vivid: end of frame) to mid-exposure.
        assert_eq!(b.flags & 0xe000, 0x2000, "flags {:#x}: not CLOCK_MONOTONIC", b.flags);
        assert!(b.from_buffer && b.timestamp > Duration::ZERO, "{b:?}");
        let origin = StampOrigin::from_v4l2_flags(b.flags);
        assert_eq!(f.captured, mid_exposure(b.timestamp, origin, exposure), "{b:?}");
        assert_eq!(f.seq, b.sequence);
        // On the dequeue's clock: no later than a frame ahead of it (vivid's
        // nominal stamps), and not long before it (TCG is slow, so 1 s).
        assert!(
            f.captured <= b.dequeued + interval,
            "captured {:?}, dequeued {:?}",
            f.captured,
            b.dequeued
        );
        assert!(
            b.dequeued - f.captured.min(b.dequeued) < Duration::from_secs(1),
            "{f:?} {b:?}"
        );
    }
    for w in frames.windows(2) {
        let ((a, _), (b, bb)) = (&w[0], &w[1]);
        println!(
            "seq {} captured {:?} (+{:?}), buffer {:?}, dequeued {:?}",
            b.seq,
            b.captured,
            b.captured - a.captured.min(b.captured),
            bb.timestamp,
            bb.dequeued
        );
        assert!(b.seq > a.seq, "sequence {} after {}", b.seq, a.seq);
        assert!(
            b.captured > a.captured,
            "captured {:?} after {:?}",
            b.captured,
            a.captured
        );
    }
    // The stamps advance by one frame interval per sequence number.
    let ((first, _), (last, _)) = (&frames[0], &frames[frames.len() - 1]);
    let per_frame = (last.captured - first.captured) / u32::try_from(last.seq - first.seq).unwrap();
    assert!(
        per_frame.abs_diff(interval) < Duration::from_millis(2),
        "{per_frame:?} per frame"
    );
    assert!(
        frames.windows(2).any(|w| w[0].0.eyes != w[1].0.eyes),
        "all frames are identical"
    );
    let stats = video.stats();
    println!("stats: {stats:?}");
    assert_eq!(stats.frames, 30);
    assert_eq!(stats.unpaired + stats.corrupt, 0, "{stats:?}");
    assert_eq!(stats.dropped, stats.seq_gaps + stats.queue_drops);
    // The gaps in `seq` are the counted drops (driver gaps, and frames the
    // queue dropped because this test read slower than the camera).
    let span = last.seq - first.seq + 1;
    assert!(
        span - 30 <= stats.dropped,
        "{span} sequence numbers for 30 frames, {stats:?}"
    );
}

#[test]
#[ignore = "needs the vivid driver: tools/vivid-test runs it in a VM"]
fn live_video_splits_a_side_by_side_frame() {
    let mut video = open_video(true);
    println!("live video: {}", video.describe());
    assert!(video.describe().contains("side by side (2 × 320×480)"));
    assert_eq!((video.eyes(), video.size()), (2, (320, 480)));
    let frames = stream(&mut video, 10);
    for (f, b) in &frames {
        assert_eq!(f.eyes.len(), 2);
        let (l, r) = (&f.eyes[0], &f.eyes[1]);
        for e in [l, r] {
            assert_eq!((e.width, e.height, e.codes.len()), (320, 480, 3 * 320 * 480));
            assert_not_constant(e, &format!("frame {}", f.seq));
        }
        // 75 % colour bars, white to black from left to right: the left eye
        // holds white … green, the right magenta … black.
        let (gl, gr) = (grey_mean(l), grey_mean(r));
        println!("seq {}: left eye mean {gl:.1}, right eye {gr:.1}", f.seq);
        assert!(gl > gr + 50.0, "left {gl:.1}, right {gr:.1}");
        let (edge_l, edge_r) = (l.grey8().pixels[240 * 320 + 4], r.grey8().pixels[240 * 320 + 315]);
        assert!(edge_l > 150 && edge_r < 30, "white bar {edge_l}, black bar {edge_r}");
        assert_eq!(video.last_buffers().len(), 1, "one device");
        assert_eq!(
            f.captured,
            mid_exposure(b.timestamp, StampOrigin::from_v4l2_flags(b.flags), f.exposure)
        );
    }
    for w in frames.windows(2) {
        assert!(w[1].0.seq > w[0].0.seq && w[1].0.captured > w[0].0.captured);
    }
    println!("stats: {:?}", video.stats());
}
