//! Tests of [`DslrCamera`] on its own: file-name filters, exposure limits
//! per mode, the ND changer, and a missing watch folder.

use super::*;
use crate::shutter::sim as shsim;

fn shutter() -> Box<dyn Shutter> {
    let wiring = crate::shutter::Wiring::default();
    let port = shsim::SimPortConfig::new(shsim::SimDevice::for_wiring(&wiring));
    let timing = crate::shutter::ShutterTiming::default();
    let (s, _) = shsim::sim_shutter(wiring, timing, port, Box::new(|_| Ok(()))).expect("shutter");
    Box::new(s)
}

fn camera(dir: &Path, mode: DslrMode) -> DslrCamera {
    let mut cfg = DslrConfig::new(dir, mode);
    cfg.arm_quiet = Duration::ZERO;
    DslrCamera::new(shutter(), cfg).expect("arm")
}

#[test]
fn names_filtered() {
    assert!(is_temp_name(".IMG_0001.JPG.tmp-1-2") && is_temp_name("a.jpg.part") && is_temp_name("x.TMP"));
    assert!(!is_temp_name("IMG_0001.JPG"));
    assert!(is_image_name("IMG_0001.JPG") && is_image_name("a.png") && !is_image_name("IMG_0001.CR2"));
}

#[test]
fn bulb_quantised_and_limited_body_passes_through() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut cam = camera(dir.path(), DslrMode::Bulb);
    assert!(cam.info().on_demand);
    assert_eq!(
        cam.set_exposure(Duration::from_micros(123_456)).expect("bulb"),
        Duration::from_millis(123)
    );
    let e = cam.set_exposure(Duration::from_millis(5)).expect_err("below bulb_min");
    assert!(matches!(e, CameraError::ControlOutOfRange { .. }), "{e}");
    assert_eq!(cam.drain().expect("drain"), 0);
    assert!(matches!(cam.set_nd(1.0), Err(CameraError::Unsupported { .. })));
    let mut cam = camera(dir.path(), DslrMode::Body).with_nd_changer(Box::new(|od| Ok(10f64.powf(-od))));
    assert_eq!(
        cam.set_exposure(Duration::from_millis(5)).expect("body"),
        Duration::from_millis(5)
    );
    assert!(cam.set_exposure(Duration::from_secs(31)).is_err());
    assert!((cam.set_nd(2.0).expect("nd") - 0.01).abs() < 1e-12);
    assert!(cam.info().limits.nd_available);
}

#[test]
fn missing_watch_folder_is_an_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = DslrConfig::new(dir.path().join("nope"), DslrMode::Body);
    let e = DslrCamera::new(shutter(), cfg)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("nope"), "{e}");
}
