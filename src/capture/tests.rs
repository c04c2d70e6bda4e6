//! The capture folder of a camera whose id is a device path.

use std::time::Duration;

use super::*;
use crate::camera::CameraInfo;
use crate::error::CameraError;
use crate::image::Frame;

/// The simulated camera under a V4L2 id: the device path as given.
struct Named {
    inner: Box<dyn Camera>,
    info: CameraInfo,
}

impl Camera for Named {
    fn info(&self) -> &CameraInfo {
        &self.info
    }
    fn set_exposure(&mut self, exposure: Duration) -> Result<Duration, CameraError> {
        self.inner.set_exposure(exposure)
    }
    fn set_gain(&mut self, gain: f64) -> Result<f64, CameraError> {
        self.inner.set_gain(gain)
    }
    fn set_nd(&mut self, od: f64) -> Result<f64, CameraError> {
        self.inner.set_nd(od)
    }
    fn drain(&mut self) -> Result<usize, CameraError> {
        self.inner.drain()
    }
    fn next_frame(&mut self) -> Result<Frame, CameraError> {
        self.inner.next_frame()
    }
}

#[test]
fn a_v4l2_device_path_names_one_capture_folder() {
    let mut cfg = Config::parse(BUILTIN_SCENE, Path::new("configs/sim.toml")).unwrap();
    (cfg.sim.width, cfg.sim.height) = (160, 120);
    cfg.bracket.stops = vec!["1/200".into(), "1/30".into()];
    let opened = open_camera(&cfg).unwrap();
    let id = "/dev/v4l/by-id/usb-X-video-index0";
    let info = CameraInfo {
        id: id.into(),
        backend: "v4l2".into(),
        ..opened.camera.info().clone()
    };
    let named = OpenedCamera {
        camera: Box::new(Named {
            inner: opened.camera,
            info,
        }),
        truth: None,
    };
    let out = tempfile::tempdir().unwrap();
    let shot = shoot_bracket(
        &cfg,
        named,
        out.path(),
        CaptureOptions {
            auto: false,
            cancel: None,
            progress: &mut |_| {},
            label: None,
            position_m: None,
        },
    )
    .unwrap();
    let name = shot.name().to_string();
    assert!(name.ends_with("-dev-v4l-by-id-usb-X-video-index0"), "{name}");
    assert!(!name.contains('/'), "{name}");
    let listed = || -> Vec<String> {
        std::fs::read_dir(out.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect()
    };
    assert_eq!(listed(), [format!(".staging-{name}")]);
    assert!(out
        .path()
        .join(format!(".staging-{name}/frames/stop00_000.png"))
        .is_file());
    // Failed, it is renamed beside it, still one folder.
    shot.fail(Error::Cancelled);
    assert_eq!(listed(), [format!("{name}.failed")]);
    assert!(out.path().join(format!("{name}.failed/manifest.json")).is_file());
}
