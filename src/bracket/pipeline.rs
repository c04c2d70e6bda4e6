//! Streaming brackets, pipelined: each stop's exposure is written while the
//! frames of the stops before it are still coming.
//!
//! A control written when the camera has delivered frame h takes effect at
//! frame h + q + L: q buffers are already captured and queued, and the
//! sensor needs L frames (the profile's `settle_frames`) to apply it
//! (DESIGN.md, "Exposure takes effect late"). Waiting for it after each
//! stop costs q + L frames at the old exposure — at the long stops, most of
//! a bracket's overhead. Instead, stop i + 1 is written r_i frames after
//! stop i (r_i = the frames stop i needs: its check window, or its stack if
//! longer), so that its first frame follows stop i's last. Frames are told
//! apart by sequence number: stop i's are h_i + q + L ..< h_i + q + L + r_i.
//!
//! Every stop is still checked as before (the same window and the same
//! [`super::settle::SettleCheck`] against the stop before it): a frame that
//! is not yet, or no longer, at its stop's exposure fails the check. A stop
//! that fails, or loses frames to drops, is shot again on its own with the
//! executor's retry (more frames skipped), and the rest of the bracket stop
//! by stop: a failure says the profile's latency is wrong (too long a
//! latency fails too — the next stop's exposure arrives early), so a wrong
//! profile costs about what it did without the pipeline.
//! A stop that moves the ND filter waits for the stop before it to end:
//! the filter acts on the next exposure, sooner than the exposure control.
//!
//! The first stop is shot on its own after the baseline: it measures q
//! (the buffers its drain discards), which the pipeline then uses.

use super::execute::{baseline, shoot_streaming, stop_event, Applied, Ctx, KeptFrame, Progress};
use super::plan::{Plan, Stop};
use super::settle::{FrameStats, Previous};
use crate::error::Error;
use crate::image::Frame;

/// A stop whose controls are written.
#[derive(Clone, Copy)]
struct Scheduled {
    /// Frames delivered when they were written (the next frame's number).
    at: u64,
    /// Exposure applied, seconds.
    exposure_s: f64,
    /// Its applied exposure.
    applied: std::time::Duration,
    /// Gain and ND transmission.
    gain: f64,
    transmission: f64,
}

/// Shoots every stop of `plan` on a streaming camera.
pub(super) fn shoot_streaming_stops(
    ctx: &mut Ctx<'_, '_>,
    plan: &Plan,
    sink: &mut dyn FnMut(KeptFrame) -> Result<(), Error>,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<(), Error> {
    let Some(first) = plan.stops.first() else {
        return Ok(());
    };
    let mut applied = Applied::none();
    progress(stop_event(plan, 0));
    applied.set(ctx, first, true)?;
    let base = baseline(ctx, first, applied.gain, applied.transmission)?;
    let prev = shoot_streaming(
        ctx,
        0,
        first,
        applied.gain,
        applied.transmission,
        Some(&base),
        1..=2,
        sink,
        progress,
    )?;
    let depth = u64::from(ctx.last_drained) + u64::from(ctx.opts.settle_frames);
    pipelined(ctx, plan, 1, prev, depth, &mut applied, sink, progress)
}

/// Frames stop `s` needs in a row: its window, or its stack if longer.
fn needs(ctx: &Ctx<'_, '_>, s: &Stop) -> u64 {
    u64::from(ctx.opts.window.max(2)).max(u64::from(s.frames))
}

/// Stops `from..` through the pipeline, `depth` = q + L frames deep.
#[allow(clippy::too_many_arguments)]
fn pipelined(
    ctx: &mut Ctx<'_, '_>,
    plan: &Plan,
    from: usize,
    mut prev: Previous,
    depth: u64,
    applied: &mut Applied,
    sink: &mut dyn FnMut(KeptFrame) -> Result<(), Error>,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<(), Error> {
    let stops = &plan.stops;
    let window = ctx.opts.window.max(2) as usize;
    let mut sched: Vec<Option<Scheduled>> = vec![None; stops.len()];
    let (mut next, mut cur) = (from, from);
    let mut head = ctx.last_seq.map_or(0, |s| s + 1);
    // The current stop's frames so far.
    let mut frames: Vec<(Frame, FrameStats)> = Vec::new();
    let mut kept = 0u32;
    let mut median = f64::NAN;
    while cur < stops.len() {
        // Write every stop that is due: r frames after the one before it,
        // or once it has ended where the ND filter moves.
        while next < stops.len() {
            let due = match sched[next - 1] {
                None => true,
                Some(p) => {
                    let r = needs(ctx, &stops[next - 1]);
                    let nd_moves = stops[next].od != stops[next - 1].od;
                    head >= p.at + r + if nd_moves { depth } else { 0 }
                }
            };
            if !due {
                break;
            }
            progress(stop_event(plan, next));
            applied.set(ctx, &stops[next], false)?;
            let exposure = ctx.cam.set_exposure(stops[next].exposure)?;
            sched[next] = Some(Scheduled {
                at: head,
                exposure_s: exposure.as_secs_f64(),
                applied: exposure,
                gain: applied.gain,
                transmission: applied.transmission,
            });
            next += 1;
        }
        let stop = &stops[cur];
        let Some(s) = sched[cur] else {
            return Err(Error::invalid(
                "the bracket",
                "internal: a stop was not scheduled; please report this",
            ));
        };
        let f = ctx.read()?;
        head = f.seq + 1;
        let begin = s.at + depth;
        if f.seq < begin {
            // Still the stop before's exposure (behind an ND move, or after
            // a retry): the settle, as without the pipeline.
            continue;
        }
        let effective = s.exposure_s * s.gain * s.transmission;
        let mut failed = None;
        if f.seq >= begin + needs(ctx, stop) {
            failed = Some(format!(
                "frame {} is past the stop's {} frames (frames dropped?)",
                f.seq,
                needs(ctx, stop)
            ));
        } else {
            let st = ctx.stats(&f);
            if frames.len() < window && kept == 0 {
                frames.push((f, st));
                if frames.len() == window {
                    let stats: Vec<FrameStats> = frames.iter().map(|x| x.1.clone()).collect();
                    match ctx.opts.check.check(&stats, s.exposure_s, effective, Some(&prev)) {
                        Ok(()) => {
                            median = stats[stats.len() / 2].mean;
                            // The newest window frames are kept first.
                            let excess = frames.len().saturating_sub(stop.frames as usize);
                            frames.drain(..excess);
                            for (frame, st) in std::mem::take(&mut frames) {
                                prev = keep(ctx, cur, &s, depth as u32, kept, frame, st, effective, sink, progress)?;
                                kept += 1;
                            }
                        }
                        Err(e) => failed = Some(e),
                    }
                }
            } else {
                // Stacked frames beyond the window: each near the window's median.
                let tol = 0.4 * median + 2.0;
                if (st.mean - median).abs() > tol {
                    return Err(Error::NotSettled {
                        stop: stop.label(),
                        detail: format!("stack frame {kept} has mean {:.1}, the window had {median:.1}", st.mean),
                    });
                }
                prev = keep(ctx, cur, &s, depth as u32, kept, f, st, effective, sink, progress)?;
                kept += 1;
            }
        }
        if let Some(why) = failed {
            tracing::warn!(stop = %stop.label(), attempt = 1, "not settled: {why}");
            // On its own, with the retry's longer skip; later stops are
            // written again after it.
            applied.set(ctx, stop, true)?;
            prev = if kept == 0 {
                shoot_streaming(
                    ctx,
                    cur,
                    stop,
                    applied.gain,
                    applied.transmission,
                    Some(&prev),
                    2..=2,
                    sink,
                    progress,
                )?
            } else {
                rest_of_stack(
                    ctx,
                    cur,
                    stop,
                    (applied.gain, applied.transmission),
                    kept,
                    median,
                    sink,
                    progress,
                )?
            };
            // A pipelined stop that fails says the profile's latency is off
            // (too short, or too long: the next stop's exposure arrives
            // early): the rest of the bracket is shot stop by stop, as
            // without the pipeline, so a wrong profile costs what it did.
            for (j, later) in stops.iter().enumerate().skip(cur + 1) {
                progress(stop_event(plan, j));
                applied.set(ctx, later, false)?;
                prev = shoot_streaming(
                    ctx,
                    j,
                    later,
                    applied.gain,
                    applied.transmission,
                    Some(&prev),
                    1..=2,
                    sink,
                    progress,
                )?;
            }
            return Ok(());
        }
        if kept >= stop.frames {
            (cur, kept) = (cur + 1, 0);
            frames.clear();
        }
    }
    Ok(())
}

/// The frames `kept..` of a stack whose pipelined run lost frames (drops):
/// its exposure written again, the retry's skip, then each frame near the
/// window's `median`, as stacked frames are.
#[allow(clippy::too_many_arguments)]
fn rest_of_stack(
    ctx: &mut Ctx<'_, '_>,
    index: usize,
    stop: &Stop,
    (gain, transmission): (f64, f64),
    kept: u32,
    median: f64,
    sink: &mut dyn FnMut(KeptFrame) -> Result<(), Error>,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Previous, Error> {
    let exposure = ctx.cam.set_exposure(stop.exposure)?;
    let n = ctx.opts.settle_frames;
    let (frames, stats, skipped) = ctx.settle_window((2 * n).max(n + 4))?;
    let s = Scheduled {
        at: 0,
        exposure_s: exposure.as_secs_f64(),
        applied: exposure,
        gain,
        transmission,
    };
    let effective = s.exposure_s * gain * transmission;
    let mut queue: Vec<(Frame, FrameStats)> = frames.into_iter().zip(stats).collect();
    let mut last = None;
    for stack_index in kept..stop.frames {
        let (f, st) = if queue.is_empty() {
            let f = ctx.read()?;
            let st = ctx.stats(&f);
            (f, st)
        } else {
            queue.remove(0)
        };
        if (st.mean - median).abs() > 0.4 * median + 2.0 {
            return Err(Error::NotSettled {
                stop: stop.label(),
                detail: format!(
                    "stack frame {stack_index} has mean {:.1}, the window had {median:.1} (after frames were dropped)",
                    st.mean
                ),
            });
        }
        last = Some(keep(
            ctx,
            index,
            &s,
            skipped,
            stack_index,
            f,
            st,
            effective,
            sink,
            progress,
        )?);
    }
    last.ok_or_else(|| Error::NotSettled {
        stop: stop.label(),
        detail: "no frames kept".into(),
    })
}

/// Hands one kept frame on; returns its statistics as the next stop's
/// reference.
#[allow(clippy::too_many_arguments)]
fn keep(
    ctx: &mut Ctx<'_, '_>,
    index: usize,
    s: &Scheduled,
    skipped: u32,
    stack_index: u32,
    frame: Frame,
    stats: FrameStats,
    effective: f64,
    sink: &mut dyn FnMut(KeptFrame) -> Result<(), Error>,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Previous, Error> {
    ctx.cancelled()?;
    let k = KeptFrame {
        frame,
        stop: index,
        stack_index,
        exposure: s.applied,
        gain: s.gain,
        transmission: s.transmission,
        settle_skipped: skipped,
        attempts: 1,
        stats: stats.clone(),
    };
    progress(Progress::Kept(&k));
    sink(k)?;
    Ok(Previous {
        stats,
        effective_s: effective,
    })
}
