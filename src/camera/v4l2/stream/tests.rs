//! Tests of the live V4L2 video that need no device: decoding, stamps, the
//! side-by-side split, the drop-oldest queue, eye pairing, config checks.

use std::time::Duration;

use super::frames::*;
use super::*;
use crate::camera::v4l2::PixelFormat;
use crate::camera::video::{EyeImage, V4L2_TSTAMP_SRC_SOE};
use crate::error::ConfigError;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

#[test]
fn yuyv_decodes_black_white_a_saturated_colour_and_clamps() {
    // 4×1 YUYV: [black, white] share U = V = 128; [red, red] is BT.601 red
    // (Y 81, Cb 90, Cr 240). Hand-computed with R = 1.164383(Y−16) +
    // 1.596027(V−128), G = 1.164383(Y−16) − 0.391762(U−128) − 0.812968(V−128),
    // B = 1.164383(Y−16) + 2.017232(U−128): red = 254.44, −0.48, −0.97.
    let data = [16, 128, 235, 128, 81, 90, 81, 240];
    let img = decode("cam", PixelFormat::Yuyv, &data, 4, 1, 0).unwrap();
    assert_eq!((img.width, img.height, img.bit_depth), (4, 1, 8));
    assert_eq!(img.rgb(0, 0), [0, 0, 0]);
    assert_eq!(img.rgb(1, 0), [255, 255, 255]);
    assert_eq!(img.rgb(2, 0), [254, 0, 0]);
    assert_eq!(img.rgb(3, 0), [254, 0, 0]);
    // Outside the limited range: clamped, never wrapped. Y 255 → 278.5 → 255;
    // Y 0 → −18.6 → 0; Y 255 with Cb = Cr = 255 → 481, 125.3, 534.5.
    let img = decode(
        "cam",
        PixelFormat::Yuyv,
        &[255, 128, 0, 128, 255, 255, 255, 255],
        4,
        1,
        0,
    )
    .unwrap();
    assert_eq!(img.rgb(0, 0), [255, 255, 255]);
    assert_eq!(img.rgb(1, 0), [0, 0, 0]);
    assert_eq!(img.rgb(2, 0), [255, 125, 255]);
    // A short buffer is an error naming the camera, not a panic.
    let e = decode("cam7", PixelFormat::Yuyv, &data[..6], 4, 1, 0).unwrap_err();
    assert!(
        matches!(&e, CameraError::BadData { camera, .. } if camera == "cam7"),
        "{e}"
    );
}

#[test]
fn mjpeg_decodes_within_jpeg_error() {
    let (w, h) = (24, 16);
    let src = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 10) as u8, (y * 15) as u8, 200]));
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
        .encode_image(&src)
        .unwrap();
    let img = decode("cam", PixelFormat::Mjpeg, &jpeg, w, h, 0).unwrap();
    assert_eq!((img.width, img.height, img.codes.len()), (w, h, (3 * w * h) as usize));
    let err = img
        .codes
        .iter()
        .zip(src.as_raw())
        .map(|(&a, &b)| (i32::from(a) - i32::from(b)).abs())
        .max()
        .unwrap();
    assert!(err <= 12, "JPEG q95 error {err}");
    assert!(
        decode("cam", PixelFormat::Mjpeg, &jpeg, w, h + 2, 0).is_err(),
        "wrong size"
    );
    assert!(decode("cam", PixelFormat::Mjpeg, &jpeg[..jpeg.len() / 3], w, h, 0).is_err());
}

#[test]
fn side_by_side_splits_into_left_and_right_halves() {
    let (w, h) = (4, 2);
    let codes: Vec<u16> = (0..3 * w * h).map(|i| i as u16).collect();
    let frame = EyeImage {
        width: w,
        height: h,
        bit_depth: 8,
        codes,
    };
    let [l, r] = split_side_by_side("sbs", &frame).unwrap();
    assert_eq!((l.width, l.height, r.width, r.height), (2, 2, 2, 2));
    for y in 0..h {
        for x in 0..2 {
            assert_eq!(l.rgb(x, y), frame.rgb(x, y));
            assert_eq!(r.rgb(x, y), frame.rgb(x + 2, y));
        }
    }
    let odd = EyeImage {
        width: 3,
        height: 1,
        bit_depth: 8,
        codes: vec![0; 9],
    };
    assert!(split_side_by_side("sbs", &odd).is_err());
}

#[test]
fn buffer_stamps_become_mid_exposure_or_fall_back_to_the_dequeue_time() {
    let e = ms(10);
    let deq = ms(5000);
    // Monotonic, end of frame (uvcvideo, vivid): stamp − T/2.
    assert_eq!(capture_time(4, 500_000, 0x2000, e, deq), (ms(4495), true));
    // Monotonic, start of exposure: stamp + T/2.
    assert_eq!(
        capture_time(4, 500_000, 0x2000 | V4L2_TSTAMP_SRC_SOE, e, deq),
        (ms(4505), true)
    );
    // Other bits (DONE, MAPPED) do not matter.
    assert_eq!(capture_time(4, 500_000, 0x2000 | 0x5, e, deq).0, ms(4495));
    // Unknown or copied clocks, zero or invalid stamps: dequeue time as end of frame.
    for (sec, usec, flags) in [
        (4, 500_000, 0),
        (4, 500_000, 0x4000),
        (0, 0, 0x2000),
        (-1, 0, 0x2000),
        (1, 2_000_000, 0x2000),
    ] {
        assert_eq!(
            capture_time(sec, usec, flags, e, deq),
            (ms(4995), false),
            "{sec} {usec} {flags:#x}"
        );
    }
    assert_eq!(timeval(3, 250), Some(Duration::new(3, 250_000)));
    assert_eq!(timeval(0, 0), None);
}

#[test]
fn the_queue_drops_the_oldest_and_counts_it() {
    let (q, rx, dropped) = DropOldest::new(2);
    for i in 0..5 {
        assert!(q.push(i));
    }
    assert_eq!(dropped.load(Ordering::Relaxed), 3);
    assert_eq!(rx.rx.try_recv(), Ok(3));
    assert_eq!(rx.rx.try_recv(), Ok(4));
    assert!(rx.rx.try_recv().is_err());
    assert!(q.push(5));
    assert_eq!(rx.rx.try_recv(), Ok(5));
    assert_eq!(dropped.load(Ordering::Relaxed), 3);
    drop(rx);
    assert!(!q.push(6), "the reader has gone");
}

#[test]
fn the_source_is_send() {
    fn send<T: Send>() {}
    send::<V4l2Video>();
}

#[derive(Debug, PartialEq)]
struct F(u64, &'static str);
impl Stamped for F {
    fn stamp(&self) -> Duration {
        ms(self.0)
    }
}

#[test]
fn eyes_pair_by_nearest_timestamp_within_half_a_frame() {
    // 30 fps: frames 33 ms apart, window 16 ms.
    let mut p = Pairer::new(ms(16));
    p.push(0, F(100, "L0"));
    assert_eq!(p.pop(), None, "no right frame yet");
    p.push(1, F(105, "R0"));
    assert_eq!(p.pop(), Some((F(100, "L0"), F(105, "R0"))));
    assert_eq!(p.unpaired, 0);
    // The right eye dropped a frame: L1 has no partner and goes.
    p.push(0, F(133, "L1"));
    p.push(0, F(166, "L2"));
    p.push(1, F(170, "R2"));
    assert_eq!(p.pop(), Some((F(166, "L2"), F(170, "R2"))));
    assert_eq!(p.unpaired, 1);
    // Within the window, but the next right frame is nearer: that one pairs.
    p.push(0, F(210, "L3"));
    p.push(1, F(196, "R3"));
    p.push(1, F(212, "R4"));
    assert_eq!(p.pop(), Some((F(210, "L3"), F(212, "R4"))));
    assert_eq!(p.unpaired, 2);
    // One eye stalls: the other's backlog is bounded, the oldest dropped.
    for i in 0..5 {
        p.push(0, F(300 + 33 * i, "L"));
    }
    assert_eq!(p.unpaired, 4);
    p.push(1, F(433, "R"));
    assert_eq!(p.pop(), Some((F(432, "L"), F(433, "R"))));
    assert_eq!(p.unpaired, 6);
    assert_eq!(p.pop(), None);
}

fn valid() -> V4l2VideoConfig {
    V4l2VideoConfig::mono("/dev/video0", 10.0)
}

fn invalid(cfg: &V4l2VideoConfig) -> (String, String) {
    match cfg.validate() {
        Err(ConfigError::Invalid { key, message }) => (key, message),
        other => panic!("{cfg:?}: {other:?}"),
    }
}

#[test]
fn config_parses_with_defaults_and_refuses_unknown_keys() {
    let cfg: V4l2VideoConfig = toml::from_str("devices = [\"/dev/video2\"]\nexposure_ms = 8").unwrap();
    assert_eq!(cfg.format, PixelFormat::Yuyv);
    assert_eq!(
        (cfg.width, cfg.height, cfg.fps, cfg.gain, cfg.side_by_side),
        (640, 480, 30, None, false)
    );
    cfg.validate().unwrap();
    let cfg: V4l2VideoConfig = toml::from_str(
        "devices = [\"/dev/a\", \"/dev/b\"]\nformat = \"mjpeg\"\nwidth = 1280\nheight = 720\nfps = 60\nexposure_ms = 4.5\ngain = 2.0",
    )
    .unwrap();
    assert_eq!(
        (cfg.format, cfg.eyes(), cfg.eye_size()),
        (PixelFormat::Mjpeg, 2, (1280, 720))
    );
    assert_eq!(cfg.exposure(), Duration::from_micros(4500));
    cfg.validate().unwrap();
    let sbs: V4l2VideoConfig =
        toml::from_str("devices = [\"/dev/a\"]\nside_by_side = true\nformat = \"mjpg\"\nexposure_ms = 4").unwrap();
    assert_eq!((sbs.eyes(), sbs.eye_size()), (2, (320, 480)));
    let e = toml::from_str::<V4l2VideoConfig>("devices = [\"/dev/a\"]\nexposure_ms = 4\nfsp = 30").unwrap_err();
    assert!(e.to_string().contains("fsp"), "{e}");
    let e = toml::from_str::<V4l2VideoConfig>("devices = [\"/dev/a\"]\nexposure_ms = 4\nformat = \"rgb\"").unwrap_err();
    assert!(e.to_string().contains("yuyv"), "{e}");
}

#[test]
fn config_checks_name_the_key_and_the_fix() {
    type Edit = Box<dyn Fn(&mut V4l2VideoConfig)>;
    let cases: Vec<(Edit, &str, &str)> = vec![
        (Box::new(|c| c.devices.clear()), "video.devices", "one per eye"),
        (
            Box::new(|c| c.devices = vec!["/a".into(), "/b".into(), "/c".into()]),
            "video.devices",
            "1 or 2",
        ),
        (
            Box::new(|c| c.devices = vec!["/a".into(), "/a".into()]),
            "video.devices",
            "side_by_side",
        ),
        (Box::new(|c| c.devices.push("".into())), "video.devices[1]", "empty"),
        (
            Box::new(|c| {
                c.devices.push("/dev/video1".into());
                c.side_by_side = true;
            }),
            "video.side_by_side",
            "one device",
        ),
        (Box::new(|c| c.width = 0), "video.width", "1 to 8192"),
        (Box::new(|c| c.height = 10_000), "video.height", "1 to 8192"),
        (Box::new(|c| c.width = 641), "video.width", "even width"),
        (
            Box::new(|c| {
                c.format = PixelFormat::Mjpeg;
                c.side_by_side = true;
                c.width = 641;
            }),
            "video.width",
            "equal halves",
        ),
        (Box::new(|c| c.fps = 0), "video.fps", "1 to 240"),
        (Box::new(|c| c.exposure_ms = 0.05), "video.exposure_ms", "0.1 ms"),
        (Box::new(|c| c.exposure_ms = f64::NAN), "video.exposure_ms", "0.1 ms"),
        (
            Box::new(|c| c.exposure_ms = 40.0),
            "video.exposure_ms",
            "lower exposure_ms or fps",
        ),
        (Box::new(|c| c.gain = Some(-1.0)), "video.gain", "positive"),
    ];
    for (edit, key, fix) in cases {
        let mut cfg = valid();
        edit(&mut cfg);
        let (k, message) = invalid(&cfg);
        assert_eq!(k, key, "{message}");
        assert!(message.contains(fix), "{key}: {message}");
    }
    // A full frame of exposure is allowed (33.3 ms at 30 fps).
    let mut cfg = valid();
    cfg.exposure_ms = 1000.0 / 30.0;
    cfg.validate().unwrap();
}

#[test]
fn open_refuses_a_bad_config_and_a_missing_device() {
    let mut cfg = valid();
    cfg.fps = 0;
    match V4l2Video::open(&cfg) {
        Err(CameraError::Unsupported { what, .. }) => assert!(what.contains("video.fps"), "{what}"),
        other => panic!("{:?}", other.err()),
    }
    let cfg = V4l2VideoConfig::mono("/dev/lightprobe/cam-NOSUCH", 10.0);
    match V4l2Video::open(&cfg) {
        Err(CameraError::Disconnected { camera, .. }) => assert_eq!(camera, "/dev/lightprobe/cam-NOSUCH"),
        other => panic!("{:?}", other.err()),
    }
}
