//! Bracket overhead: how long a bracket takes compared with the physical
//! minimum — Σ kept exposure times + settle frames × frame interval — and how
//! the profile's settle count trades time against stale frames.
//!
//! Each row runs the paper's six stops on the simulated webcam (3 frames of
//! exposure latency, 2 queued buffers, 30 fps, 0.2047 s maximum):
//! - *camera time* is the span of the simulator's frame clock: what a real
//!   camera with these timings would take, including drained buffers, settle
//!   frames, the baseline and retries;
//! - *wall time* is what this machine took (compute, plus sleeping when the
//!   simulator paces frames in real time).

use std::time::{Duration, Instant};

use crate::bracket::{execute_bracket, plan_bracket, ExecOptions, Linearizer, RequestedStop, Roi, SettleCheck};
use crate::camera::sim::{SimCamera, SimParams};
use crate::camera::Camera;
use crate::envmap::{Environment, ProceduralSky};
use crate::error::Error;
use crate::units::paper_stops;

/// One measured configuration.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    /// What was run.
    pub label: String,
    /// Profile settle frames.
    pub settle_frames: u32,
    /// Σ exposure + settle × interval.
    pub physical_min_s: f64,
    /// Simulated camera time.
    pub camera_s: f64,
    /// Wall time here.
    pub wall_s: f64,
    /// Frames read from the camera.
    pub frames_read: u64,
    /// Frames kept.
    pub frames_kept: usize,
    /// Kept frames whose true exposure differed from the stop's (must be 0).
    pub stale_kept: usize,
    /// Stops that needed the retry.
    pub retries: usize,
    /// Error, if the bracket failed.
    pub error: Option<String>,
}

/// Runs the bracket benchmark. `realtime` paces the simulator like a real
/// camera; `width`×`height` sets the frame size (compute cost).
pub fn run(realtime: bool, width: u32, height: u32) -> Result<Vec<Row>, Error> {
    let mut rows = Vec::new();
    for settle in [0u32, 1, 2, 3, 4, 6] {
        rows.push(one(realtime, width, height, settle)?);
    }
    Ok(rows)
}

fn one(realtime: bool, width: u32, height: u32, settle: u32) -> Result<Row, Error> {
    let mut p = SimParams {
        width,
        height,
        realtime,
        ..SimParams::default()
    };
    p.lens.fx *= width as f64 / 1280.0;
    p.lens.fy *= width as f64 / 1280.0;
    let latency = p.latency_frames;
    let mut cam = SimCamera::new(p, &Environment::Procedural(ProceduralSky::default()))?;
    let truth = cam.truth();
    let r = truth.sensor.response.clone();
    let lin = Linearizer::from_fn(truth.sensor.output_bits, move |y| r.inverse(y));
    let stops: Vec<RequestedStop> = paper_stops()
        .into_iter()
        .map(|exposure| RequestedStop { exposure, od: 0.0 })
        .collect();
    let plan = plan_bracket(&stops, &cam.info().limits, 1.0, 1, false);
    let opts = ExecOptions {
        settle_frames: settle,
        window: 3,
        check: SettleCheck {
            mains_hz: 0.0,
            linearizer: Some(&lin),
        },
        roi: Some(Roi {
            cx: truth.ball.cx,
            cy: truth.ball.cy,
            r: truth.ball.radius,
        }),
        clip: 0.98,
        dark: 0.06,
        cancel: None,
    };
    let (clock0, wall0) = (cam.clock(), Instant::now());
    let mut kept = Vec::new();
    let mut retries = std::collections::BTreeSet::new();
    let result = execute_bracket(
        &mut cam,
        &plan,
        &opts,
        &mut |k| {
            if k.attempts > 1 {
                retries.insert(k.stop);
            }
            kept.push((k.frame.seq, k.exposure));
            Ok(())
        },
        &mut |_| {},
    );
    let wall = wall0.elapsed();
    let camera = cam.clock() - clock0;
    let stale_kept = kept
        .iter()
        .filter(|(seq, e)| truth.frame(*seq).is_none_or(|t| t.exposure != *e))
        .count();
    let interval = cam.info().limits.frame_interval;
    let physical = plan.stops.iter().map(|s| s.exposure * s.frames).sum::<Duration>()
        + interval * (latency as u32 * plan.stops.len() as u32);
    let (frames_read, error) = match &result {
        Ok(r) => (r.frames_read, None),
        Err(e) => (0, Some(e.to_string())),
    };
    Ok(Row {
        label: format!("paper stops, {width}×{height}, latency {latency}"),
        settle_frames: settle,
        physical_min_s: physical.as_secs_f64(),
        camera_s: camera.as_secs_f64(),
        wall_s: wall.as_secs_f64(),
        frames_read,
        frames_kept: kept.len(),
        stale_kept,
        retries: retries.len(),
        error,
    })
}

/// Formats rows as a table.
pub fn table(rows: &[Row]) -> String {
    let mut s = String::from(
        "settle | physical min s | camera s | camera/min | wall s | wall/min | read | kept | stale | retries | result\n",
    );
    s += "------ | -------------- | -------- | ---------- | ------ | -------- | ---- | ---- | ----- | ------- | ------\n";
    for r in rows {
        s += &format!(
            "{:>6} | {:>14.3} | {:>8.3} | {:>10.2} | {:>6.2} | {:>8.2} | {:>4} | {:>4} | {:>5} | {:>7} | {}\n",
            r.settle_frames,
            r.physical_min_s,
            r.camera_s,
            r.camera_s / r.physical_min_s,
            r.wall_s,
            r.wall_s / r.physical_min_s,
            r.frames_read,
            r.frames_kept,
            r.stale_kept,
            r.retries,
            r.error.as_deref().unwrap_or("ok")
        );
    }
    s
}
