//! Tests of the V4L2 backend that need no device: opening what is not one,
//! errno classification, sequence tracking, the ND changer and formats.

use super::device::{classify, EACCES, EBUSY, EIO, ENODEV, ENOSPC};
use super::*;
use crate::units::nd_transmission;

#[test]
fn open_missing_device_is_a_clear_error() {
    let e = V4l2Camera::open(V4l2Options::new("/dev/lightprobe/cam-NOSUCH"))
        .err()
        .unwrap();
    match &e {
        CameraError::Disconnected { camera, detail } => {
            assert_eq!(camera, "/dev/lightprobe/cam-NOSUCH");
            assert!(detail.contains("plugged in"), "{detail}");
        }
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn open_through_a_symlink_keeps_the_link_as_id() {
    // /dev/null opens but is no V4L2 device: the capability query fails
    // with a device error (ENOTTY), not a panic, and names the link.
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("cam-TEST123");
    std::os::unix::fs::symlink("/dev/null", &link).unwrap();
    let e = V4l2Camera::open(V4l2Options::new(&link)).err().unwrap();
    match &e {
        CameraError::Device { camera, context, .. } => {
            assert_eq!(camera, &link.display().to_string());
            assert_eq!(context, "query capabilities");
        }
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn errors_are_classified() {
    let gone = Path::new("/nonexistent/video9");
    let here = Path::new("/");
    let err = |c: i32, node: &Path, ctx: &str| classify("cam", node, ctx.into(), io::Error::from_raw_os_error(c));
    assert!(matches!(err(ENODEV, here, "capture"), CameraError::Disconnected { .. }));
    assert!(matches!(err(EIO, gone, "capture"), CameraError::Disconnected { .. }));
    assert!(matches!(err(EIO, here, "capture"), CameraError::Device { .. }));
    let e = err(EACCES, here, "open");
    assert!(e.to_string().contains("`video` group"), "{e}");
    let e = err(EACCES, here, "set exposure_time_absolute = 50");
    assert!(e.to_string().contains("manual mode"), "{e}");
    let busy = err(EBUSY, here, "set format").to_string();
    assert!(busy.contains("another program"), "{busy}");
    let bw = err(ENOSPC, here, "capture").to_string();
    assert!(bw.contains("USB bandwidth"), "{bw}");
}

#[test]
fn sequence_gaps_wraps_and_restarts() {
    let mut t = SeqTracker::default();
    assert_eq!(t.observe(7), (7, 0));
    assert_eq!(t.observe(8), (8, 0));
    assert_eq!(t.observe(11), (11, 2)); // 9 and 10 dropped
    t.restarted(); // STREAMOFF/STREAMON: the driver counts from 0 again
    assert_eq!(t.observe(0), (12, 0));
    assert_eq!(t.observe(1), (13, 0));
    assert_eq!(t.observe(0), (14, 0)); // the driver restarted on its own
    assert_eq!(t.dropped, 2);
    let mut t = SeqTracker::default();
    t.observe(u32::MAX - 1);
    assert_eq!(t.observe(u32::MAX), (u64::from(u32::MAX), 0));
    assert_eq!(t.observe(1), ((1 << 32) + 1, 1)); // wrapped, 2^32 dropped
}

#[test]
fn nd_needs_a_filter_changer() {
    assert_eq!(fit_nd("c", None, 0.0).unwrap(), 1.0);
    let e = fit_nd("c", None, 1.0).unwrap_err();
    assert!(matches!(&e, CameraError::Unsupported { what, .. } if what.contains("[filter]")));
    assert!(fit_nd("c", None, f64::NAN).is_err());
    let fitted = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let log = fitted.clone();
    let mut changer: NdChanger = Box::new(move |od| {
        log.lock().unwrap().push(od);
        Ok(nd_transmission(od))
    });
    assert!((fit_nd("c", Some(&mut changer), 2.0).unwrap() - 0.01).abs() < 1e-12);
    assert_eq!(*fitted.lock().unwrap(), [2.0]);
    // The transmission is the changer's (a measured filter), not 10^-OD.
    let mut measured: NdChanger = Box::new(|_| Ok(0.0123));
    assert_eq!(fit_nd("c", Some(&mut measured), 2.0).unwrap(), 0.0123);
    let mut failing: NdChanger = Box::new(|_| {
        Err(CameraError::Unsupported {
            camera: "wheel".into(),
            what: "turn".into(),
        })
    });
    assert!(fit_nd("c", Some(&mut failing), 1.0).is_err());
}

#[test]
fn pixel_formats() {
    assert_eq!("YUYV".parse::<PixelFormat>(), Ok(PixelFormat::Yuyv));
    assert_eq!("mjpeg".parse::<PixelFormat>(), Ok(PixelFormat::Mjpeg));
    assert!("rgb3".parse::<PixelFormat>().is_err());
    assert_eq!(u32::from(PixelFormat::Yuyv.fourcc()), 0x5659_5559); // v4l2_fourcc('Y','U','Y','V')
    assert_eq!(PixelFormat::Mjpeg.fourcc().to_string(), "MJPG");
    let o = V4l2Options::new("/dev/video0");
    assert_eq!(o.formats, [PixelFormat::Yuyv, PixelFormat::Mjpeg]);
}

#[test]
fn camera_is_send() {
    fn send<T: Send>() {}
    send::<V4l2Camera>();
}
