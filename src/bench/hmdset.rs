//! What an HMD engineer photographs to calibrate a headset, from the
//! simulated stereo HMD ([`crate::camera::sim::hmd`]): board pairs for
//! `lightprobe stereo` and a still bracket of each eye for `lightprobe
//! response`. The live loop then reads only what those commands measure
//! (`configs/hmd-sim/`), never the simulator's truth; `tools/hmd-sim-calibrate`
//! runs the whole chain.
//!
//! Boards: a simulated operator holds the board in front of the head at
//! poses of the left eye's sampler (`sample_poses_with`: 50–80% of its
//! width, tilted, rolled, slid over the image) that both eyes see whole,
//! both eyes exposing the same instant through the same sensor, noise and
//! lens as the live frames; the head is still.
//! Bracket: the head still, turned to the chrome ball from 0.25 m of it (the
//! ball shows the whole environment: every radiance from the ground to the
//! sky, which a response recovery needs), frames at exposures a stop apart
//! around the streaming one.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use crate::calib::board::Board;
use crate::camera::sim::hmd::{looking_at, Shot, SimHmd, EYES};
use crate::camera::sim::views::{sample_poses_with, PoseSampling};
use crate::error::Error;
use crate::image::Target;
use crate::io::atomic::write_atomic;
use crate::io::png::encode_8bit;

/// Eye folder names.
pub const EYE_NAMES: [&str; 2] = ["left", "right"];

/// The codes of an 8-bit eye frame as an RGB PNG, written atomically.
fn write_png(path: &Path, hmd: &SimHmd, codes: &[u16]) -> Result<(), Error> {
    let bytes: Vec<u8> = codes.iter().map(|&c| c.min(255) as u8).collect();
    let png = encode_8bit(hmd.params.width, hmd.params.height, 3, &bytes)?;
    write_atomic(path, &png)
}

fn check_8bit(hmd: &SimHmd) -> Result<(), Error> {
    if hmd.params.sensor.output_bits != 8 {
        return Err(Error::invalid(
            "sim.sensor.output_bits",
            "the calibration set is written as 8-bit PNG: set output_bits = 8",
        ));
    }
    Ok(())
}

/// Writes `n` board pairs `DIR/{left,right}/board-NN.png`; returns the two
/// globs for `lightprobe stereo --left/--right`.
pub fn write_board_pairs(hmd: &SimHmd, board: &Board, n: usize, dir: &Path) -> Result<[String; 2], Error> {
    check_8bit(hmd)?;
    // Poses of the left eye's sampler, kept where every printed corner is
    // inside both eyes with a margin (the right eye sees the board shifted
    // by f·B/Z), the board a little smaller so that most are.
    let how = PoseSampling {
        fill: (0.5, 0.8),
        ..PoseSampling::default()
    };
    let right_from_left = hmd.params.right_from_left();
    let ((x0, x1), (y0, y1)) = board.printed_extent();
    let corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)].map(|(x, y)| glam::DVec3::new(x, y, 0.0));
    let inside = |cam: &crate::geom::CameraModel, pose: &crate::geom::Rigid| {
        let m = 0.02 * cam.width as f64;
        corners.iter().all(|c| {
            cam.project(pose.apply(*c))
                .is_some_and(|q| q.x > m && q.y > m && q.x < cam.width as f64 - m && q.y < cam.height as f64 - m)
        })
    };
    let poses: Vec<crate::geom::Rigid> =
        sample_poses_with(&hmd.cameras[0], board.printed_extent(), 4 * n, hmd.params.seed, &how)
            .into_iter()
            .filter(|p| inside(&hmd.cameras[1], &right_from_left.compose(p)))
            .take(n)
            .collect();
    let target: Arc<dyn Target> = Arc::new(board.clone());
    for eye in EYES {
        std::fs::create_dir_all(dir.join(EYE_NAMES[eye]))
            .map_err(|e| Error::io("creating the board folder", dir, e))?;
    }
    for (k, pose) in poses.iter().enumerate() {
        let shot = Shot {
            held: Some((target.clone(), *pose)),
            ..hmd.streaming(true)
        };
        for eye in EYES {
            let codes = hmd.expose(eye, k as u64, &shot);
            write_png(&dir.join(EYE_NAMES[eye]).join(format!("board-{k:02}.png")), hmd, &codes)?;
        }
    }
    Ok(EYE_NAMES.map(|e| dir.join(e).join("board-*.png").display().to_string()))
}

/// Writes a still bracket of each eye, `stops` frames a stop apart centred
/// on the streaming exposure, as `DIR/{left,right}/stop-N.png` with an
/// exposure list `DIR/{left,right}/list.txt` (`PATH SECONDS gain=G`) for
/// `lightprobe response`; returns the two lists.
pub fn write_brackets(hmd: &SimHmd, stops: usize, dir: &Path) -> Result<[PathBuf; 2], Error> {
    check_8bit(hmd)?;
    let base = hmd.params.exposure_ms * 1e-3;
    let half = (stops as f64 - 1.0) / 2.0;
    let rest = hmd.params.world_from_head(0.0).translation;
    let ball = hmd.ball_centre_world;
    let head = looking_at(ball + (rest - ball).normalize() * 0.25, ball);
    let mut lists = Vec::new();
    for eye in EYES {
        let d = dir.join(EYE_NAMES[eye]);
        std::fs::create_dir_all(&d).map_err(|e| Error::io("creating the bracket folder", &d, e))?;
        let mut list = String::new();
        for k in 0..stops {
            let t = base * 2f64.powf(k as f64 - half);
            let shot = Shot {
                exposure: Duration::from_secs_f64(t),
                head: Some(head),
                ..hmd.streaming(true)
            };
            // Each frame its own noise: seq k of a still head.
            let codes = hmd.expose(eye, k as u64, &shot);
            let name = format!("stop-{k}.png");
            write_png(&d.join(&name), hmd, &codes)?;
            list += &format!("{name} {t:e} gain={}\n", shot.gain);
        }
        let path = d.join("list.txt");
        write_atomic(&path, list.as_bytes())?;
        lists.push(path);
    }
    Ok([lists[0].clone(), lists[1].clone()])
}
