//! `--auto`: derive the stops from metering frames — model only what the
//! scene needs.
//!
//! 1. Meter at 1/30 s (clamped to the camera).
//! 2. Step down by `step_ev` until no ball sample clips, or the camera's
//!    minimum is reached; then, if an ND density is allowed and the camera
//!    can fit one, continue through the filter. Whatever still clips is
//!    reported.
//! 3. Step up until the darkest `dark_percentile` % of ball samples sit above
//!    the noise floor, stacking frames past a webcam's maximum (stacking k
//!    frames lowers the noise floor by √k), within the time budget.
//! 4. Drop stops that add no unclipped information: a stop whose
//!    well-exposed samples (between the noise floor and the clip level) are
//!    all well exposed in some other kept stop goes, as long as its neighbours
//!    still overlap (≥ 1% of samples) so that the response can be recovered.
//! 5. Cap at `max_stops`, dropping the stops with the least unique coverage.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::execute::ExecOptions;
use super::plan::RequestedStop;
use super::settle::frame_stats_strided;
use crate::camera::Camera;
use crate::error::Error;
use crate::units::{fmt_exposure, nd_transmission};

/// Limits for `--auto`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AutoLimits {
    /// Most stops in the final plan.
    pub max_stops: u32,
    /// Total exposure-time budget, seconds.
    pub time_budget_s: f64,
    /// Step between candidate stops, in EV (factor 2^step).
    pub step_ev: f64,
    /// Code at or above which a pixel counts as clipped (fraction of max).
    pub clip_level: f64,
    /// The darkest `dark_percentile` % of ball pixels must sit above this
    /// code (fraction of max), the noise floor.
    pub noise_floor: f64,
    /// Percentile for the dark check.
    pub dark_percentile: f64,
    /// ND optical density `--auto` may add when the shortest stop still clips.
    pub nd_od: Option<f64>,
}

impl Default for AutoLimits {
    fn default() -> Self {
        AutoLimits {
            max_stops: 9,
            time_budget_s: 30.0,
            step_ev: 2.0,
            clip_level: 0.98,
            noise_floor: 0.06,
            dark_percentile: 1.0,
            nd_od: None,
        }
    }
}

/// The derived plan and why.
#[derive(Clone, Debug, Default)]
pub struct AutoOutcome {
    /// Stops to shoot, shortest effective exposure first.
    pub stops: Vec<RequestedStop>,
    /// One line per metering step and per drop.
    pub decisions: Vec<String>,
    /// What still clips or stays dark.
    pub warnings: Vec<String>,
}

struct Metered {
    stop: RequestedStop,
    /// Clipped fraction over every ROI pixel (mean over the stacked frames).
    clipped_full: f64,
    effective_s: f64,
    samples: Vec<f32>,
    max_code: f32,
}

impl Metered {
    fn clipped(&self) -> f64 {
        self.clipped_full
    }
    fn percentile(&self, p: f64) -> f32 {
        let mut v = self.samples.clone();
        v.sort_by(f32::total_cmp);
        v.get(((p / 100.0) * v.len() as f64) as usize).copied().unwrap_or(0.0)
    }
    fn well(&self, lim: &AutoLimits) -> Vec<bool> {
        let (lo, hi) = (
            (lim.noise_floor * self.max_code as f64) as f32,
            (lim.clip_level * self.max_code as f64) as f32,
        );
        self.samples.iter().map(|&v| v > lo && v < hi).collect()
    }
}

fn meter(cam: &mut dyn Camera, opts: &ExecOptions<'_>, stop: RequestedStop) -> Result<Metered, Error> {
    let lim = cam.info().limits.clone();
    let k = (stop.exposure.as_secs_f64() / lim.exposure_max.as_secs_f64() - 1e-9)
        .ceil()
        .max(1.0) as u32;
    let per = (stop.exposure / k).clamp(lim.exposure_min, lim.exposure_max);
    let t = cam.set_nd(stop.od)?;
    let applied = cam.set_exposure(per)?;
    if !cam.info().on_demand {
        cam.drain()?;
        cam.skip_frames(opts.settle_frames as usize)?;
    }
    let mut acc: Vec<f32> = Vec::new();
    let mut max_code = 255.0;
    let mut clipped_full = 0.0;
    for _ in 0..k {
        let f = cam.next_frame()?;
        let s = frame_stats_strided(&f, opts.roi, opts.clip, opts.dark, 1);
        max_code = s.max_code as f32;
        clipped_full += s.clipped / k as f64;
        if acc.is_empty() {
            acc = vec![0.0; s.samples.len()];
        }
        for (a, &v) in acc.iter_mut().zip(&s.samples) {
            *a += v as f32 / k as f32;
        }
    }
    let effective_s = applied.as_secs_f64() * k as f64 * t;
    Ok(Metered {
        stop: RequestedStop {
            exposure: applied * k,
            od: stop.od,
        },
        clipped_full,
        effective_s,
        samples: acc,
        max_code,
    })
}

/// Meters the scene and returns the stops it needs.
pub fn auto_plan(
    cam: &mut dyn Camera,
    opts: &ExecOptions<'_>,
    lim: &AutoLimits,
    roi_note: &str,
) -> Result<AutoOutcome, Error> {
    let limits = cam.info().limits.clone();
    let on_demand = cam.info().on_demand;
    let step = 2f64.powf(lim.step_ev);
    let mut out = AutoOutcome::default();
    let t0 = Duration::from_secs_f64(1.0 / 30.0).clamp(limits.exposure_min, limits.exposure_max);
    let mut metered = vec![meter(cam, opts, RequestedStop { exposure: t0, od: 0.0 })?];
    out.decisions
        .push(format!("metered {} over {roi_note}", fmt_exposure(t0)));
    let budget = |m: &[Metered]| m.iter().map(|x| x.stop.exposure.as_secs_f64()).sum::<f64>();

    // Shorter stops until nothing clips.
    loop {
        let last = metered
            .iter()
            .min_by(|a, b| a.effective_s.total_cmp(&b.effective_s))
            .expect("metered is non-empty");
        let clipped = last.clipped();
        if clipped == 0.0 || metered.len() as u32 >= 3 * lim.max_stops {
            break;
        }
        let want = last.effective_s / step;
        let next = if want >= limits.exposure_min.as_secs_f64() {
            RequestedStop {
                exposure: Duration::from_secs_f64(want),
                od: 0.0,
            }
        } else if let (Some(od), true) = (lim.nd_od, limits.nd_available) {
            let t = (want / nd_transmission(od))
                .clamp(limits.exposure_min.as_secs_f64(), limits.exposure_max.as_secs_f64());
            if last.stop.od == od && last.stop.exposure <= limits.exposure_min {
                out.warnings.push(format!(
                    "{:.3}% of ball samples clip even at the minimum exposure through ND {od}",
                    clipped * 100.0
                ));
                break;
            }
            RequestedStop {
                exposure: Duration::from_secs_f64(t),
                od,
            }
        } else {
            out.warnings.push(format!(
                "{:.3}% of ball samples still clip at the camera's minimum exposure {}; their radiance will be a lower bound (set bracket.auto_limits.nd_od to add an ND stop)",
                clipped * 100.0,
                fmt_exposure(limits.exposure_min)
            ));
            break;
        };
        let m = meter(cam, opts, next)?;
        out.decisions
            .push(format!("{}: {:.3}% clipped", label(&m.stop), m.clipped() * 100.0));
        metered.push(m);
    }

    // Longer stops until the darkest samples clear the noise floor.
    let floor = |m: &Metered| lim.noise_floor * m.max_code as f64;
    loop {
        let last = metered
            .iter()
            .max_by(|a, b| a.effective_s.total_cmp(&b.effective_s))
            .expect("metered is non-empty");
        let p = last.percentile(lim.dark_percentile) as f64;
        if p > floor(last) {
            break;
        }
        let t = last.stop.exposure.as_secs_f64() * step;
        let max_single = limits.exposure_max.as_secs_f64();
        if (on_demand && last.stop.exposure >= limits.exposure_max) || budget(&metered) + t > lim.time_budget_s {
            out.warnings.push(format!(
                "the darkest {}% of ball samples stay at code {p:.1}, below the noise floor {:.1}, at {} (limit: {})",
                lim.dark_percentile,
                floor(last),
                fmt_exposure(last.stop.exposure),
                if on_demand { "camera maximum" } else { "time budget" }
            ));
            break;
        }
        let t = if on_demand { t.min(max_single) } else { t };
        let m = meter(
            cam,
            opts,
            RequestedStop {
                exposure: Duration::from_secs_f64(t),
                od: 0.0,
            },
        )?;
        out.decisions.push(format!(
            "{}: darkest {}% at code {:.1} (floor {:.1})",
            fmt_exposure(m.stop.exposure),
            lim.dark_percentile,
            m.percentile(lim.dark_percentile),
            floor(&m)
        ));
        metered.push(m);
    }

    metered.sort_by(|a, b| a.effective_s.total_cmp(&b.effective_s));
    prune(&mut metered, lim, &mut out);
    out.stops = metered.iter().map(|m| m.stop).collect();
    Ok(out)
}

fn prune(metered: &mut Vec<Metered>, lim: &AutoLimits, out: &mut AutoOutcome) {
    let n_samples = metered.first().map_or(0, |m| m.samples.len()).max(1);
    loop {
        let wells: Vec<Vec<bool>> = metered.iter().map(|m| m.well(lim)).collect();
        let unique = |i: usize| -> usize {
            (0..n_samples)
                .filter(|&s| wells[i][s] && !(0..wells.len()).any(|j| j != i && wells[j][s]))
                .count()
        };
        let overlap = |a: usize, b: usize| (0..n_samples).filter(|&s| wells[a][s] && wells[b][s]).count();
        let over_cap = metered.len() as u32 > lim.max_stops;
        let candidate = (0..metered.len())
            .filter(|&i| {
                let neighbours_ok = i == 0 || i + 1 == metered.len() || overlap(i - 1, i + 1) * 100 >= n_samples;
                over_cap || (neighbours_ok && unique(i) == 0)
            })
            .min_by_key(|&i| unique(i));
        let Some(i) = candidate else { break };
        if metered.len() <= 1 {
            break;
        }
        let u = unique(i);
        let m = metered.remove(i);
        out.decisions.push(format!(
            "dropped {}: {u} samples ({:.2}%) well exposed only there{}",
            label(&m.stop),
            100.0 * u as f64 / n_samples as f64,
            if over_cap { " (over max_stops)" } else { "" }
        ));
        if over_cap && u > 0 {
            out.warnings.push(format!(
                "max_stops dropped {} with {u} uniquely exposed samples",
                label(&m.stop)
            ));
        }
    }
}

fn label(s: &RequestedStop) -> String {
    if s.od > 0.0 {
        format!("{} ND{}", fmt_exposure(s.exposure), s.od)
    } else {
        fmt_exposure(s.exposure)
    }
}
