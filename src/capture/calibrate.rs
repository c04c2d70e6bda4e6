//! The frames a live calibration (`lightprobe calibrate --live`, the daemon's
//! `calibrate` job) reads: the configured camera's, as 8-bit grey.
//!
//! It lives here, not in `calib`, because it opens the camera a config names;
//! `calib` itself only takes frames.

use crate::calib::board::Board;
use crate::calib::render::{self, Gray8};
use crate::config::{Backend, Config};
use crate::error::Error;

/// Frames from the configured camera as 8-bit grey; for the simulated
/// camera, a simulated operator sweeping the board through its lens.
pub fn live_board_source(
    cfg: &Config,
    board: &Board,
) -> Result<Box<dyn FnMut() -> Result<Gray8, Error> + Send>, Error> {
    if cfg.camera.backend == Backend::Sim {
        let model = cfg.sim.camera_model();
        let poses = render::sample_poses(&model, board.printed_extent(), 400, cfg.sim.seed);
        let rays = render::RayMap::new(&model, 2);
        let settings = render::RenderSettings::default();
        let board = board.clone();
        let seed = cfg.sim.seed;
        let mut k = 0usize;
        return Ok(Box::new(move || {
            let i = k;
            k += 1;
            Ok(render::render_view(
                &rays,
                &board,
                &poses[i % poses.len()],
                &settings,
                seed,
                i as u64,
            ))
        }));
    }
    let mut opened = super::open_camera(cfg)?;
    Ok(Box::new(move || {
        let f = opened.camera.next_frame()?;
        let scale = 255.0 / f.max_code().max(1) as f64;
        let pixels = f
            .pixels
            .chunks(3)
            .map(|p| {
                ((p[0] as f64 * 0.299 + p[1] as f64 * 0.587 + p[2] as f64 * 0.114) * scale)
                    .round()
                    .min(255.0) as u8
            })
            .collect();
        Ok(Gray8 {
            width: f.width,
            height: f.height,
            pixels,
        })
    }))
}
