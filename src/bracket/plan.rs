//! The bracket plan: which exposures to shoot, clamped to what the camera can
//! do, with stacking for stops beyond a webcam's longest exposure.
//!
//! In: requested stops (time, ND density) and [`CameraLimits`]. Out: a
//! [`Plan`] of executable [`Stop`]s, each with the per-frame exposure, the
//! number of frames, and every warning the clamping produced.
//!
//! Stacking: a stop t longer than the camera's maximum t_max is shot as
//! k = ⌈t / t_max⌉ frames of t/k each (quantised to the camera's step), so the
//! summed exposure is t. Stacking averages noise down by √k; it cannot extend
//! the highlights, which is why the short end is never stacked.

use std::time::Duration;

use serde::Serialize;

use crate::camera::CameraLimits;
use crate::units::fmt_exposure;

/// A stop as the operator asked for it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RequestedStop {
    /// Exposure time.
    pub exposure: Duration,
    /// ND optical density (0 = none).
    pub od: f64,
}

/// A stop the executor can shoot.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Stop {
    /// What was asked for.
    #[serde(with = "crate::manifest::secs")]
    pub requested: Duration,
    /// Exposure of each frame, after clamping and quantisation.
    #[serde(with = "crate::manifest::secs")]
    pub exposure: Duration,
    /// Frames to keep (stacked frames, or `frames_per_stop`).
    pub frames: u32,
    /// Whether the frames are a stack standing in for one longer exposure.
    pub stacked: bool,
    /// ND optical density.
    pub od: f64,
    /// Linear gain.
    pub gain: f64,
    /// What clamping did.
    pub warnings: Vec<String>,
}

impl Stop {
    /// Effective exposure of one frame: time × gain × ND transmission.
    pub fn effective_exposure_s(&self) -> f64 {
        self.exposure.as_secs_f64() * self.gain * crate::units::nd_transmission(self.od)
    }

    /// A label such as `1/200 s` or `2 s (10×0.2 s)` or `1/200 s ND3`.
    pub fn label(&self) -> String {
        let mut s = fmt_exposure(self.requested);
        if self.stacked {
            s += &format!(" ({}×{})", self.frames, fmt_exposure(self.exposure));
        }
        if self.od > 0.0 {
            s += &format!(" ND{}", self.od);
        }
        s
    }
}

/// An executable plan.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Plan {
    /// Stops, shortest effective exposure first.
    pub stops: Vec<Stop>,
    /// Warnings about the plan as a whole.
    pub warnings: Vec<String>,
    /// How the plan was decided (fixed list, `--auto` steps).
    pub decisions: Vec<String>,
}

fn quantize(t: Duration, step: Duration) -> Duration {
    if step.is_zero() {
        return t;
    }
    let n = (t.as_nanos() as f64 / step.as_nanos() as f64).round().max(1.0);
    Duration::from_nanos((n * step.as_nanos() as f64) as u64)
}

/// Clamps and stacks the requested stops for a camera.
///
/// `on_demand` cameras (a DSLR) never stack: each frame is its own exposure.
/// Requests that end up identical are merged with a warning.
pub fn plan_bracket(
    requests: &[RequestedStop],
    limits: &CameraLimits,
    gain: f64,
    frames_per_stop: u32,
    on_demand: bool,
) -> Plan {
    let mut plan = Plan::default();
    let gain_applied = gain.clamp(limits.gain_min, limits.gain_max);
    if gain_applied != gain {
        plan.warnings.push(format!(
            "gain {gain} is outside the camera's {}..={}; using {gain_applied}",
            limits.gain_min, limits.gain_max
        ));
    }
    for r in requests {
        let mut warnings = Vec::new();
        let mut t = r.exposure;
        let (mut frames, mut stacked) = (frames_per_stop.max(1), false);
        if t < limits.exposure_min {
            warnings.push(format!(
                "{} is shorter than the camera's minimum {}; clamped (add an ND filter to go darker)",
                fmt_exposure(t),
                fmt_exposure(limits.exposure_min)
            ));
            t = limits.exposure_min;
        }
        if t > limits.exposure_max {
            if on_demand {
                warnings.push(format!(
                    "{} is longer than the camera's maximum {}; clamped",
                    fmt_exposure(t),
                    fmt_exposure(limits.exposure_max)
                ));
                t = limits.exposure_max;
            } else {
                let k = (t.as_secs_f64() / limits.exposure_max.as_secs_f64() - 1e-9).ceil() as u32;
                let per = quantize(t / k, limits.exposure_step).min(limits.exposure_max);
                warnings.push(format!(
                    "{} is longer than the camera's maximum {}; stacking {k} frames of {}",
                    fmt_exposure(r.exposure),
                    fmt_exposure(limits.exposure_max),
                    fmt_exposure(per)
                ));
                t = per;
                frames = k.max(frames);
                stacked = true;
            }
        }
        let q = quantize(t, limits.exposure_step).clamp(limits.exposure_min, limits.exposure_max);
        let rel = (q.as_secs_f64() - t.as_secs_f64()).abs() / t.as_secs_f64();
        if rel > 0.005 {
            warnings.push(format!(
                "{} quantised to {} ({:.1}%)",
                fmt_exposure(t),
                fmt_exposure(q),
                rel * 100.0
            ));
        }
        if r.od > 0.0 && !limits.nd_available {
            plan.warnings.push(format!(
                "stop {} needs ND {} but no filter changer is configured; dropped (set [filter] kind = \"prompt\")",
                fmt_exposure(r.exposure),
                r.od
            ));
            continue;
        }
        let stop = Stop {
            requested: r.exposure,
            exposure: q,
            frames,
            stacked,
            od: r.od,
            gain: gain_applied,
            warnings,
        };
        if let Some(dup) = plan
            .stops
            .iter()
            .find(|s| s.exposure == stop.exposure && s.od == stop.od && s.frames == stop.frames)
        {
            plan.warnings.push(format!(
                "stop {} is the same as {} after clamping; dropped",
                stop.label(),
                dup.label()
            ));
            continue;
        }
        plan.stops.push(stop);
    }
    plan.stops.sort_by(|a, b| {
        (a.effective_exposure_s() * a.frames as f64).total_cmp(&(b.effective_exposure_s() * b.frames as f64))
    });
    plan
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::paper_stops;

    fn webcam() -> CameraLimits {
        CameraLimits {
            exposure_min: Duration::from_micros(100),
            exposure_max: Duration::from_micros(204_700),
            exposure_step: Duration::from_micros(100),
            gain_min: 1.0,
            gain_max: 8.0,
            frame_interval: Duration::from_secs_f64(1.0 / 30.0),
            nd_available: false,
        }
    }

    fn req(ts: &[Duration]) -> Vec<RequestedStop> {
        ts.iter().map(|&exposure| RequestedStop { exposure, od: 0.0 }).collect()
    }

    #[test]
    fn webcam_stacks_the_long_paper_stops() {
        let p = plan_bracket(&req(&paper_stops()), &webcam(), 1.0, 1, false);
        assert_eq!(p.stops.len(), 6);
        let frames: Vec<u32> = p.stops.iter().map(|s| s.frames).collect();
        assert_eq!(frames, vec![1, 1, 1, 3, 5, 10]);
        for s in &p.stops {
            let total = s.exposure.as_secs_f64() * s.frames as f64;
            assert!(
                (total - s.requested.as_secs_f64()).abs() / s.requested.as_secs_f64() < 0.01,
                "{s:?}"
            );
            assert!(s.exposure <= webcam().exposure_max);
            assert_eq!(s.stacked, s.frames > 1);
            assert_eq!(
                s.stacked,
                !s.warnings.is_empty() && s.warnings.iter().any(|w| w.contains("stacking"))
            );
        }
        // 1/30 s is 333.3 units: quantised to 333 (0.1%), below the warning threshold.
        assert_eq!(p.stops[2].exposure, Duration::from_micros(33_300));
    }

    #[test]
    fn dslr_clamps_instead_of_stacking() {
        let mut lim = webcam();
        lim.exposure_max = Duration::from_secs(1);
        let p = plan_bracket(&req(&paper_stops()), &lim, 1.0, 1, true);
        assert!(p.stops.iter().all(|s| s.frames == 1 && !s.stacked));
        // 1 s and 2 s both clamp to 1 s: one is dropped as a duplicate.
        assert_eq!(p.stops.len(), 5);
        assert!(p.warnings.iter().any(|w| w.contains("same as")), "{:?}", p.warnings);
    }

    #[test]
    fn short_stop_clamps_to_minimum_with_warning() {
        let p = plan_bracket(&req(&[Duration::from_micros(20)]), &webcam(), 1.0, 1, false);
        assert_eq!(p.stops[0].exposure, Duration::from_micros(100));
        assert!(p.stops[0].warnings[0].contains("shorter than the camera's minimum"));
    }

    #[test]
    fn nd_stop_needs_a_filter_and_gain_clamps() {
        let r = [RequestedStop {
            exposure: Duration::from_millis(5),
            od: 3.0,
        }];
        let p = plan_bracket(&r, &webcam(), 20.0, 1, false);
        assert!(p.stops.is_empty());
        assert!(p.warnings.iter().any(|w| w.contains("ND 3")));
        assert!(p.warnings.iter().any(|w| w.contains("gain 20")));
        let mut lim = webcam();
        lim.nd_available = true;
        let p = plan_bracket(&r, &lim, 1.0, 1, false);
        assert!((p.stops[0].effective_exposure_s() - 5e-6).abs() < 1e-12);
    }
}
