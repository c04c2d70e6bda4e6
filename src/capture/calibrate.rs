//! The frames a live calibration (`lightprobe calibrate --live`, the daemon's
//! `calibrate` job) reads: the configured camera's, as 8-bit grey.
//!
//! It lives here, not in `calib`, because it opens the camera a config names;
//! `calib` itself only takes frames.
//!
//! On the simulated camera a simulated operator holds the board up in front
//! of the lens ([`SimCamera::hold`]), at a new seeded pose every frame
//! ([`sample_poses`]: 60–90% of the width, tilted, rolled, slid into every
//! part of the image). The board is a card in the camera's own scene, lit by
//! its environment, and the frames come through the same sensor, response
//! and noise as a capture's. The simulator has no auto exposure, so the
//! source meters first, as a webcam's auto exposure would.

use std::sync::Arc;
use std::time::Duration;

use crate::calib::board::Board;
use crate::camera::sim::card::{Card, Irradiance};
use crate::camera::sim::views::sample_poses;
use crate::camera::sim::SimCamera;
use crate::camera::Camera;
use crate::config::{Backend, Config};
use crate::error::Error;
use crate::image::{grey_of, Frame, Gray8, Target};

/// Where the meter puts the 99th percentile of a frame's grey (of 255).
const METER_TARGET: f64 = 200.0;

/// Frames from the configured camera as 8-bit grey; for the simulated
/// camera, a simulated operator sweeping the board through its view.
pub fn live_board_source(
    cfg: &Config,
    board: &Board,
) -> Result<Box<dyn FnMut() -> Result<Gray8, Error> + Send>, Error> {
    if cfg.camera.backend == Backend::Sim {
        let (mut cam, env) = super::sim_camera_and_environment(cfg)?;
        let irr = Irradiance::of(&env);
        let world_from_cam = cam.truth().world_from_cam;
        let poses = sample_poses(&cfg.sim.camera_model(), board.printed_extent(), 400, cfg.sim.seed);
        let target: Arc<dyn Target> = Arc::new(board.clone());
        let held = move |i: usize| Card::facing(target.clone(), poses[i % poses.len()], &world_from_cam, &irr);
        cam.hold(Some(held(0)));
        meter(&mut cam, cfg.profile.settle_frames as usize)?;
        let mut k = 0usize;
        return Ok(Box::new(move || {
            cam.hold(Some(held(k)));
            k += 1;
            Ok(grey(&cam.next_frame()?))
        }));
    }
    let mut opened = super::open_camera(cfg)?;
    Ok(Box::new(move || Ok(grey(&opened.camera.next_frame()?))))
}

/// A frame's 8-bit grey ([`grey_of`]).
fn grey(f: &Frame) -> Gray8 {
    grey_of(f.width, f.height, f.bit_depth, &f.pixels)
}

/// Sets the exposure so that the 99th percentile of the grey lands near
/// [`METER_TARGET`]: a few steps, each after the exposure latency
/// (`settle` frames after a drain). Codes follow a gamma-like response, so
/// a step scales the exposure by (target / p99)^2.2, at most 8× either way.
fn meter(cam: &mut SimCamera, settle: usize) -> Result<(), Error> {
    let lim = cam.info().limits.clone();
    let mut exposure = Duration::from_millis(10);
    for _ in 0..8 {
        let applied = cam.set_exposure(exposure.clamp(lim.exposure_min, lim.exposure_max))?;
        cam.drain()?;
        cam.skip_frames(settle)?;
        let mut g = grey(&cam.next_frame()?).pixels;
        let k = (g.len() * 99 / 100).min(g.len() - 1);
        let p99 = *g.select_nth_unstable(k).1 as f64;
        if (p99 - METER_TARGET).abs() < 20.0 {
            break;
        }
        let ratio = if p99 >= 254.0 {
            0.25
        } else {
            (METER_TARGET / p99.max(1.0)).powf(2.2).clamp(0.125, 8.0)
        };
        exposure = applied.mul_f64(ratio);
        if (applied == lim.exposure_max && ratio > 1.0) || (applied == lim.exposure_min && ratio < 1.0) {
            break;
        }
    }
    Ok(())
}
