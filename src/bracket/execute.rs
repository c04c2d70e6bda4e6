//! The bracket executor: shoots a [`Plan`] on one camera, waiting for each
//! exposure to settle.
//!
//! For a streaming camera, per stop (DESIGN.md, "Exposure takes effect late"):
//! 1. fit the ND filter and set gain and exposure (manual mode is the
//!    backend's job), keeping what the camera says it applied;
//! 2. drain the queued buffers and skip the profile's settle frames;
//! 3. check a window of frames ([`SettleCheck`]): consistent, moved in the
//!    expected direction, and at the expected ratio once a response is known;
//! 4. on failure retry once — write the exposure again and skip
//!    max(2N, N + 4) frames — then fail the stop with [`Error::NotSettled`].
//!
//! The first stop has no predecessor, so a baseline is measured first at an
//! exposure 4× away with a generous settle; the first stop is then checked
//! against it like any other.
//!
//! An on-demand camera (DSLR) fires once per kept frame; its EXIF exposure is
//! what gets recorded.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::plan::{Plan, Stop};
use super::settle::{frame_stats, FrameStats, Previous, Roi, SettleCheck};
use crate::camera::Camera;
use crate::error::Error;
use crate::image::Frame;
use crate::units::fmt_exposure;

/// Executor settings.
pub struct ExecOptions<'a> {
    /// Settle frames from the camera profile.
    pub settle_frames: u32,
    /// Frames in the check window.
    pub window: u32,
    /// The check.
    pub check: SettleCheck<'a>,
    /// Ball region for statistics.
    pub roi: Option<Roi>,
    /// Clip level (fraction of full scale) for clipped fractions.
    pub clip: f64,
    /// Dark level (fraction of full scale).
    pub dark: f64,
    /// Set to cancel between frames.
    pub cancel: Option<&'a AtomicBool>,
}

/// A frame the bracket keeps, with everything the manifest records.
pub struct KeptFrame {
    /// The frame.
    pub frame: Frame,
    /// Its stop's index in the plan.
    pub stop: usize,
    /// Position within the stop's frames.
    pub stack_index: u32,
    /// Exposure applied (EXIF if reported).
    pub exposure: Duration,
    /// Gain applied.
    pub gain: f64,
    /// ND transmission in the path.
    pub transmission: f64,
    /// Frames between the exposure change and this stop's window: drained
    /// and skipped (all attempts), or the pipeline's depth q + L where the
    /// change was written ahead ([`super::pipeline`]).
    pub settle_skipped: u32,
    /// Settle attempts.
    pub attempts: u32,
    /// Clipped/dark statistics.
    pub stats: FrameStats,
}

/// Progress events.
pub enum Progress<'a> {
    /// Starting stop `index` of `total`.
    Stop {
        /// Index.
        index: usize,
        /// Count.
        total: usize,
        /// Label.
        label: String,
        /// The plan's warnings for it (clamped, stacked).
        warnings: Vec<String>,
    },
    /// A frame is kept (before it goes to the bracket's sink): the
    /// operator's page shows each stop's first as it lands.
    Kept(&'a KeptFrame),
}

/// What the executor did.
#[derive(Clone, Debug, Default)]
pub struct BracketReport {
    /// Frames read from the camera, of every kind.
    pub frames_read: u64,
    /// Σ kept exposure + settle frames × frame interval.
    pub physical_min: Duration,
    /// Wall time.
    pub wall: Duration,
    /// Warnings raised while shooting.
    pub warnings: Vec<String>,
}

pub(super) struct Ctx<'c, 'o> {
    pub(super) cam: &'c mut dyn Camera,
    pub(super) opts: &'c ExecOptions<'o>,
    pub(super) report: BracketReport,
    /// Sequence number of the last frame read.
    pub(super) last_seq: Option<u64>,
    /// Buffers the last drain discarded (the camera's queue depth).
    pub(super) last_drained: u32,
}

/// The ND and gain in the light path now.
pub(super) struct Applied {
    pub(super) od: f64,
    pub(super) gain: f64,
    pub(super) transmission: f64,
}

impl Applied {
    /// Nothing applied yet.
    pub(super) fn none() -> Applied {
        Applied {
            od: f64::NAN,
            gain: f64::NAN,
            transmission: 1.0,
        }
    }

    /// Moves the ND filter and sets the gain where `stop` needs other values
    /// (every time when `force`).
    pub(super) fn set(&mut self, ctx: &mut Ctx<'_, '_>, stop: &Stop, force: bool) -> Result<(), Error> {
        if force || stop.od != self.od {
            self.od = stop.od;
            self.transmission = ctx.cam.set_nd(stop.od)?;
        }
        if force || stop.gain != self.gain {
            self.gain = ctx.cam.set_gain(stop.gain)?;
        }
        Ok(())
    }
}

impl Ctx<'_, '_> {
    pub(super) fn cancelled(&self) -> Result<(), Error> {
        match self.opts.cancel {
            Some(c) if c.load(Ordering::Relaxed) => Err(Error::Cancelled),
            _ => Ok(()),
        }
    }

    pub(super) fn read(&mut self) -> Result<Frame, Error> {
        self.cancelled()?;
        self.report.frames_read += 1;
        let f = self.cam.next_frame()?;
        self.last_seq = Some(f.seq);
        Ok(f)
    }

    pub(super) fn stats(&self, f: &Frame) -> FrameStats {
        frame_stats(f, self.opts.roi, self.opts.clip, self.opts.dark)
    }

    /// Drains, skips `skip`, reads a window. Returns (frames, stats, skipped).
    pub(super) fn settle_window(&mut self, skip: u32) -> Result<(Vec<Frame>, Vec<FrameStats>, u32), Error> {
        let drained = self.cam.drain()? as u32;
        self.last_drained = drained;
        self.cancelled()?;
        self.cam.skip_frames(skip as usize)?;
        self.report.frames_read += (drained + skip) as u64;
        let mut frames = Vec::new();
        let mut stats = Vec::new();
        for _ in 0..self.opts.window.max(2) {
            let f = self.read()?;
            stats.push(self.stats(&f));
            frames.push(f);
        }
        Ok((frames, stats, drained + skip))
    }
}

/// Shoots `plan` on `cam`, handing each kept frame to `sink` as soon as it is
/// checked (so memory stays at one stop's frames).
pub fn execute_bracket(
    cam: &mut dyn Camera,
    plan: &Plan,
    opts: &ExecOptions<'_>,
    sink: &mut dyn FnMut(KeptFrame) -> Result<(), Error>,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<BracketReport, Error> {
    let start = Instant::now();
    let on_demand = cam.info().on_demand;
    let interval = cam.info().limits.frame_interval;
    let mut ctx = Ctx {
        cam,
        opts,
        report: BracketReport::default(),
        last_seq: None,
        last_drained: 0,
    };
    if on_demand {
        let mut applied = Applied::none();
        for (i, stop) in plan.stops.iter().enumerate() {
            progress(stop_event(plan, i));
            applied.set(&mut ctx, stop, i == 0)?;
            shoot_on_demand(&mut ctx, i, stop, applied.gain, applied.transmission, sink, progress)?;
        }
    } else {
        super::pipeline::shoot_streaming_stops(&mut ctx, plan, sink, progress)?;
        ctx.report.physical_min += interval * opts.settle_frames * plan.stops.len() as u32;
    }
    ctx.report.physical_min += plan.stops.iter().map(|s| s.exposure * s.frames).sum::<Duration>();
    ctx.report.wall = start.elapsed();
    Ok(ctx.report)
}

/// The progress event for starting stop `i`.
pub(super) fn stop_event(plan: &Plan, i: usize) -> Progress<'static> {
    let stop = &plan.stops[i];
    Progress::Stop {
        index: i,
        total: plan.stops.len(),
        label: stop.label(),
        warnings: stop.warnings.clone(),
    }
}

/// Measures a reference 4× away from the first stop, with a generous settle.
pub(super) fn baseline(ctx: &mut Ctx<'_, '_>, first: &Stop, gain: f64, transmission: f64) -> Result<Previous, Error> {
    let lim = ctx.cam.info().limits.clone();
    let up = first.exposure * 4;
    let t = if up <= lim.exposure_max {
        up
    } else {
        (first.exposure / 4).max(lim.exposure_min)
    };
    let applied = ctx.cam.set_exposure(t)?;
    let n = ctx.opts.settle_frames;
    let (_, stats, _) = ctx.settle_window((2 * n).max(n + 4))?;
    let last = stats.last().cloned().ok_or_else(|| Error::NotSettled {
        stop: "baseline".into(),
        detail: "no frames".into(),
    })?;
    Ok(Previous {
        stats: last,
        effective_s: applied.as_secs_f64() * gain * transmission,
    })
}

/// Shoots one stop on its own: sets its exposure, drains, skips the settle
/// frames and checks a window, for `attempts` (1 and 2, the retry skipping
/// more; or only 2, the retry of a stop the pipeline could not settle).
#[allow(clippy::too_many_arguments)]
pub(super) fn shoot_streaming(
    ctx: &mut Ctx<'_, '_>,
    index: usize,
    stop: &Stop,
    gain: f64,
    transmission: f64,
    prev: Option<&Previous>,
    attempts: std::ops::RangeInclusive<u32>,
    sink: &mut dyn FnMut(KeptFrame) -> Result<(), Error>,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Previous, Error> {
    let n = ctx.opts.settle_frames;
    let mut skipped = 0;
    let mut last_err = String::new();
    for attempt in attempts {
        let applied = ctx.cam.set_exposure(stop.exposure)?;
        let effective = applied.as_secs_f64() * gain * transmission;
        let skip = if attempt == 1 { n } else { (2 * n).max(n + 4) };
        let (frames, stats, s) = ctx.settle_window(skip)?;
        skipped += s;
        match ctx.opts.check.check(&stats, applied.as_secs_f64(), effective, prev) {
            Ok(()) => {
                let median = stats[stats.len() / 2].mean;
                let keep = Keep {
                    index,
                    stop,
                    applied,
                    gain,
                    transmission,
                    skipped,
                    attempt,
                };
                let last = keep_frames(ctx, &keep, frames, stats, median, sink, progress)?;
                return Ok(Previous {
                    stats: last,
                    effective_s: effective,
                });
            }
            Err(e) => {
                tracing::warn!(stop = %stop.label(), attempt, "not settled: {e}");
                last_err = e;
            }
        }
    }
    Err(Error::NotSettled {
        stop: stop.label(),
        detail: format!(
            "{last_err} (after a retry; {skipped} frames skipped; profile settle_frames = {n}: run `lightprobe measure-latency`, and check the camera is in manual exposure)"
        ),
    })
}

pub(super) struct Keep<'s> {
    pub(super) index: usize,
    pub(super) stop: &'s Stop,
    pub(super) applied: Duration,
    pub(super) gain: f64,
    pub(super) transmission: f64,
    pub(super) skipped: u32,
    pub(super) attempt: u32,
}

pub(super) fn keep_frames(
    ctx: &mut Ctx<'_, '_>,
    k: &Keep<'_>,
    window: Vec<Frame>,
    stats: Vec<FrameStats>,
    median: f64,
    sink: &mut dyn FnMut(KeptFrame) -> Result<(), Error>,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<FrameStats, Error> {
    let wanted = k.stop.frames as usize;
    // Keep the newest window frames first, then read more.
    let mut queue: Vec<(Frame, FrameStats)> = window.into_iter().zip(stats).collect();
    let excess = queue.len().saturating_sub(wanted);
    queue.drain(..excess);
    let mut last = None;
    for stack_index in 0..wanted {
        let (frame, st) = if queue.is_empty() {
            let f = ctx.read()?;
            let s = ctx.stats(&f);
            let tol = 0.4 * median + 2.0;
            if (s.mean - median).abs() > tol {
                return Err(Error::NotSettled {
                    stop: k.stop.label(),
                    detail: format!(
                        "stack frame {stack_index} has mean {:.1}, the window had {median:.1}",
                        s.mean
                    ),
                });
            }
            (f, s)
        } else {
            queue.remove(0)
        };
        last = Some(st.clone());
        let kept = KeptFrame {
            frame,
            stop: k.index,
            stack_index: stack_index as u32,
            exposure: k.applied,
            gain: k.gain,
            transmission: k.transmission,
            settle_skipped: k.skipped,
            attempts: k.attempt,
            stats: st,
        };
        progress(Progress::Kept(&kept));
        sink(kept)?;
    }
    last.ok_or_else(|| Error::NotSettled {
        stop: k.stop.label(),
        detail: "no frames kept".into(),
    })
}

fn shoot_on_demand(
    ctx: &mut Ctx<'_, '_>,
    index: usize,
    stop: &Stop,
    gain: f64,
    transmission: f64,
    sink: &mut dyn FnMut(KeptFrame) -> Result<(), Error>,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<(), Error> {
    let asked = ctx.cam.set_exposure(stop.exposure)?;
    for stack_index in 0..stop.frames {
        let frame = ctx.read()?;
        let exposure = frame.reported.as_ref().map(|r| r.exposure).unwrap_or(asked);
        let off = (exposure.as_secs_f64() / asked.as_secs_f64()).log2().abs();
        if off > 1.0 / 3.0 {
            ctx.report.warnings.push(format!(
                "stop {}: the frame's EXIF says {} (plan {}); recording the EXIF value",
                stop.label(),
                fmt_exposure(exposure),
                fmt_exposure(asked)
            ));
        }
        let stats = ctx.stats(&frame);
        let kept = KeptFrame {
            frame,
            stop: index,
            stack_index,
            exposure,
            gain,
            transmission,
            settle_skipped: 0,
            attempts: 1,
            stats,
        };
        progress(Progress::Kept(&kept));
        sink(kept)?;
    }
    Ok(())
}
