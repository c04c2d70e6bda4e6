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
use crate::units::{fmt_exposure, nd_transmission};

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
    /// Frames skipped before this stop's window (drained + settle, all attempts).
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

struct Ctx<'c, 'o> {
    cam: &'c mut dyn Camera,
    opts: &'c ExecOptions<'o>,
    report: BracketReport,
}

impl Ctx<'_, '_> {
    fn cancelled(&self) -> Result<(), Error> {
        match self.opts.cancel {
            Some(c) if c.load(Ordering::Relaxed) => Err(Error::Cancelled),
            _ => Ok(()),
        }
    }

    fn read(&mut self) -> Result<Frame, Error> {
        self.cancelled()?;
        self.report.frames_read += 1;
        Ok(self.cam.next_frame()?)
    }

    fn stats(&self, f: &Frame) -> FrameStats {
        frame_stats(f, self.opts.roi, self.opts.clip, self.opts.dark)
    }

    /// Drains, skips `skip`, reads a window. Returns (frames, stats, skipped).
    fn settle_window(&mut self, skip: u32) -> Result<(Vec<Frame>, Vec<FrameStats>, u32), Error> {
        let drained = self.cam.drain()? as u32;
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
    };
    let mut prev: Option<Previous> = None;
    let mut od = 0.0;
    let mut gain = f64::NAN;
    for (i, stop) in plan.stops.iter().enumerate() {
        progress(Progress::Stop {
            index: i,
            total: plan.stops.len(),
            label: stop.label(),
            warnings: stop.warnings.clone(),
        });
        let transmission = if stop.od != od || i == 0 {
            od = stop.od;
            ctx.cam.set_nd(stop.od)?
        } else {
            nd_transmission(od)
        };
        if stop.gain != gain {
            gain = ctx.cam.set_gain(stop.gain)?;
        }
        if on_demand {
            shoot_on_demand(&mut ctx, i, stop, gain, transmission, sink, progress)?;
            continue;
        }
        if prev.is_none() {
            prev = Some(baseline(&mut ctx, stop, gain, transmission)?);
        }
        let kept = shoot_streaming(&mut ctx, i, stop, gain, transmission, prev.as_ref(), sink, progress)?;
        prev = Some(kept);
        ctx.report.physical_min += interval * opts.settle_frames;
    }
    ctx.report.physical_min += plan.stops.iter().map(|s| s.exposure * s.frames).sum::<Duration>();
    ctx.report.wall = start.elapsed();
    Ok(ctx.report)
}

/// Measures a reference 4× away from the first stop, with a generous settle.
fn baseline(ctx: &mut Ctx<'_, '_>, first: &Stop, gain: f64, transmission: f64) -> Result<Previous, Error> {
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

#[allow(clippy::too_many_arguments)]
fn shoot_streaming(
    ctx: &mut Ctx<'_, '_>,
    index: usize,
    stop: &Stop,
    gain: f64,
    transmission: f64,
    prev: Option<&Previous>,
    sink: &mut dyn FnMut(KeptFrame) -> Result<(), Error>,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Previous, Error> {
    let n = ctx.opts.settle_frames;
    let mut skipped = 0;
    let mut last_err = String::new();
    for attempt in 1..=2u32 {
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

struct Keep<'s> {
    index: usize,
    stop: &'s Stop,
    applied: Duration,
    gain: f64,
    transmission: f64,
    skipped: u32,
    attempt: u32,
}

fn keep_frames(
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
