//! `lightprobe measure-latency`: how many frames an exposure change takes to
//! land, after the queued buffers are drained.
//!
//! Method: settle generously at a low exposure t and at 4t to learn both
//! brightness levels; then, `trials` times, switch between them, drain, and
//! count the frames whose mean is still on the old side of the midpoint. The
//! profile stores the largest count seen.

use std::time::Duration;

use super::settle::{frame_stats, Roi};
use crate::camera::Camera;
use crate::error::Error;
use crate::units::fmt_exposure;

/// What the measurement saw.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LatencyReport {
    /// Settle frames to store: the maximum over trials.
    pub settle_frames: u32,
    /// Stale frames seen in each trial.
    pub per_trial: Vec<u32>,
    /// The two exposures used.
    pub exposures: (String, String),
    /// Their settled mean codes.
    pub levels: (f64, f64),
}

const MAX_WAIT: u32 = 30;

fn level(cam: &mut dyn Camera, roi: Option<Roi>) -> Result<f64, Error> {
    let f = cam.next_frame()?;
    Ok(frame_stats(&f, roi, 0.98, 0.02).mean)
}

/// Measures exposure latency on `cam`.
pub fn measure_latency(cam: &mut dyn Camera, roi: Option<Roi>, trials: u32) -> Result<LatencyReport, Error> {
    let lim = cam.info().limits.clone();
    let mut lo = Duration::from_millis(5).clamp(lim.exposure_min, lim.exposure_max);
    let mut levels = (0.0, 0.0);
    // Find a pair that differs clearly and is neither black nor clipped.
    for _ in 0..6 {
        let hi = (lo * 4).min(lim.exposure_max);
        let mut settled = |t: Duration| -> Result<f64, Error> {
            cam.set_exposure(t)?;
            cam.drain()?;
            cam.skip_frames(MAX_WAIT as usize)?;
            level(cam, roi)
        };
        levels = (settled(lo)?, settled(hi)?);
        let full = ((1u32 << cam.info().bit_depth) - 1) as f64;
        if levels.1 - levels.0 > 0.08 * full {
            break;
        }
        lo = if levels.1 > 0.9 * full {
            (lo / 4).max(lim.exposure_min)
        } else {
            (lo * 4).min(lim.exposure_max / 4)
        };
    }
    let hi = (lo * 4).min(lim.exposure_max);
    let mid = 0.5 * (levels.0 + levels.1);
    if levels.1 - levels.0 < 4.0 {
        return Err(Error::NotSettled {
            stop: "measure-latency".into(),
            detail: format!(
                "brightness does not follow exposure ({} → {:.1}, {} → {:.1}): is the lens capped, or exposure stuck in auto?",
                fmt_exposure(lo),
                levels.0,
                fmt_exposure(hi),
                levels.1
            ),
        });
    }
    let mut per_trial = Vec::new();
    let mut at_hi = true;
    for _ in 0..trials.max(1) {
        let (target, old_high) = if at_hi { (lo, true) } else { (hi, false) };
        cam.set_exposure(target)?;
        cam.drain()?;
        let mut stale = 0;
        loop {
            let m = level(cam, roi)?;
            let still_old = if old_high { m > mid } else { m < mid };
            if !still_old {
                break;
            }
            stale += 1;
            if stale >= MAX_WAIT {
                return Err(Error::NotSettled {
                    stop: fmt_exposure(target),
                    detail: format!(
                        "brightness did not change within {MAX_WAIT} frames: the exposure control may be stuck"
                    ),
                });
            }
        }
        per_trial.push(stale);
        at_hi = !at_hi;
    }
    Ok(LatencyReport {
        settle_frames: per_trial.iter().copied().max().unwrap_or(0),
        per_trial,
        exposures: (fmt_exposure(lo), fmt_exposure(hi)),
        levels,
    })
}
