//! `bench live --soak N`: one long run of the loop (2×320×240 by default,
//! the profile's samples and shadow lights, the head on its path), the
//! process's resident memory and the frame time sampled every
//! [`SoakOptions::every`] frames, and their growth: the mean of the first
//! 10% of the samples against the last 10%, and a least-squares slope.
//!
//! RSS is `/proc/self/statm`'s resident pages times the page size (the
//! kernel's `AT_PAGESZ`, from `/proc/self/auxv`). The frame time of a
//! sample is the mean wall time of the steps since the one before.
//!
//! What grows by design: [`LiveLoop`](crate::render::seethrough::run::LiveLoop)
//! keeps every frame's [`FrameRecord`] for its report, so its memory grows
//! by about [`SoakOptions::record_bytes`] a frame; the soak itself keeps
//! one latency (8 bytes) a frame, allocated up front.

use std::path::{Path, PathBuf};

use super::Rig;
use crate::error::Error;
use crate::plot::{palette, Plot, Series};
use crate::render::seethrough::report::{FrameRecord, Spread};

/// What to run.
#[derive(Clone, Debug)]
pub struct SoakOptions {
    /// The HMD profile.
    pub profile: PathBuf,
    /// Each eye's size.
    pub size: (u32, u32),
    /// Frames measured.
    pub frames: u64,
    /// Frames before them.
    pub warmup: u64,
    /// A sample every this many frames.
    pub every: u64,
    /// Track the marker, or draw at the simulator's rest pose.
    pub tracking: bool,
    /// Light with this capture's probe.
    pub capture: Option<PathBuf>,
}

impl SoakOptions {
    /// `frames` at 2×320×240, sampled every 100, tracked.
    pub fn new(profile: impl Into<PathBuf>, frames: u64) -> SoakOptions {
        SoakOptions {
            profile: profile.into(),
            size: super::SOAK_SIZE,
            frames,
            warmup: 10,
            every: 100,
            tracking: true,
            capture: None,
        }
    }

    /// What the loop keeps of each frame (its [`FrameRecord`]), bytes.
    pub fn record_bytes() -> usize {
        std::mem::size_of::<FrameRecord>()
    }
}

/// One sample.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct SoakSample {
    /// Frames measured so far.
    pub frame: u64,
    /// Resident memory, MiB.
    pub rss_mib: f64,
    /// Mean step wall time since the last sample, ms.
    pub frame_ms: f64,
}

/// How a quantity moved over the run.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Growth {
    /// Mean over the first 10% of the samples.
    pub first: f64,
    /// Mean over the last 10%.
    pub last: f64,
    /// Least-squares slope, per 1000 frames.
    pub slope_per_1000: f64,
}

impl Growth {
    /// Of `(frame, value)` points.
    pub fn of(points: &[(f64, f64)]) -> Growth {
        if points.is_empty() {
            return Growth::default();
        }
        let k = (points.len() / 10).max(1);
        let mean = |p: &[(f64, f64)]| p.iter().map(|q| q.1).sum::<f64>() / p.len() as f64;
        let n = points.len() as f64;
        let (mx, my) = (
            points.iter().map(|p| p.0).sum::<f64>() / n,
            points.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        Growth {
            first: mean(&points[..k]),
            last: mean(&points[points.len() - k..]),
            slope_per_1000: if sxx > 0.0 { 1000.0 * sxy / sxx } else { 0.0 },
        }
    }
}

/// The soak's measurements.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Soak {
    /// The adapter.
    pub adapter: String,
    /// Each eye's size.
    pub size: (u32, u32),
    /// Frames measured.
    pub frames: u64,
    /// A sample every this many frames.
    pub every: u64,
    /// Samples and shadow lights drawn (the profile's).
    pub config: (u32, usize),
    /// Tracked or at the rest pose.
    pub tracking: bool,
    /// The samples.
    pub samples: Vec<SoakSample>,
    /// RSS, MiB.
    pub rss: Growth,
    /// Frame time, ms.
    pub frame_ms: Growth,
    /// Over the whole run.
    pub fps: f64,
    /// Capture → read-back over the whole run, ms.
    pub latency_ms: Spread,
    /// Video frames skipped.
    pub dropped: u64,
    /// Frames shown again.
    pub stale: u64,
    /// [`SoakOptions::record_bytes`].
    pub record_bytes: usize,
}

/// Runs the soak; writes its two plots into `out`.
pub fn soak(opts: &SoakOptions, out: &Path) -> Result<Soak, Error> {
    let rig = Rig::new(&opts.profile, opts.size, opts.tracking, opts.capture.as_deref())?;
    let live = &rig.profile().live;
    let (samples_n, lights_n) = (live.max_samples, live.max_shadow_lights);
    let motion = rig.profile().sim.as_ref().map(|s| s.head.motion.clone());
    let page = page_size();
    let every = opts.every.max(1);
    let mut latency = Vec::with_capacity(opts.frames as usize);
    let (mut samples, mut acc_ms, mut n) = (Vec::new(), 0.0, 0u64);
    let (mut last_seq, mut dropped, mut stale) = (None::<u64>, 0, 0);
    let (wall, _) = rig.run(
        samples_n,
        lights_n,
        motion.unwrap_or(crate::camera::sim::hmd::Motion::Still),
        (opts.warmup, opts.frames),
        |r, step| {
            latency.push(r.latency_ms);
            if let Some(s) = last_seq {
                dropped += r.seq.saturating_sub(s + 1);
            }
            last_seq = Some(r.seq);
            stale += r.stale as u64;
            acc_ms += step.as_secs_f64() * 1e3;
            n += 1;
            if n % every == 0 {
                samples.push(SoakSample {
                    frame: n,
                    rss_mib: rss_bytes(page).map_or(f64::NAN, |b| b as f64 / (1 << 20) as f64),
                    frame_ms: acc_ms / every as f64,
                });
                acc_ms = 0.0;
            }
        },
    )?;
    let pts = |f: &dyn Fn(&SoakSample) -> f64| -> Vec<(f64, f64)> {
        samples.iter().map(|s| (s.frame as f64, f(s))).collect()
    };
    let s = Soak {
        adapter: rig.adapter().to_string(),
        size: opts.size,
        frames: opts.frames,
        every,
        config: (samples_n, lights_n),
        tracking: opts.tracking,
        rss: Growth::of(&pts(&|s| s.rss_mib)),
        frame_ms: Growth::of(&pts(&|s| s.frame_ms)),
        fps: opts.frames as f64 / wall.max(1e-9),
        latency_ms: Spread::of(latency),
        dropped,
        stale,
        record_bytes: SoakOptions::record_bytes(),
        samples,
    };
    plot(&s, out)?;
    Ok(s)
}

/// The process's resident memory, bytes (none off Linux).
pub fn rss_bytes(page: u64) -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let resident: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(resident * page)
}

/// The page size: `AT_PAGESZ` (6) of the auxiliary vector, pairs of
/// native-endian words; 4096 where it cannot be read.
pub fn page_size() -> u64 {
    const AT_PAGESZ: u64 = 6;
    let w = std::mem::size_of::<usize>();
    let word = |b: &[u8]| -> u64 {
        let mut a = [0u8; 8];
        a[..w].copy_from_slice(b);
        if w == 8 {
            u64::from_ne_bytes(a)
        } else {
            u32::from_ne_bytes([a[0], a[1], a[2], a[3]]) as u64
        }
    };
    std::fs::read("/proc/self/auxv")
        .ok()
        .and_then(|b| {
            b.chunks_exact(2 * w)
                .map(|p| (word(&p[..w]), word(&p[w..])))
                .find(|&(k, _)| k == AT_PAGESZ)
                .map(|(_, v)| v)
        })
        .filter(|&v| v > 0)
        .unwrap_or(4096)
}

fn plot(s: &Soak, dir: &Path) -> Result<(), Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
    let pts = |f: &dyn Fn(&SoakSample) -> f64| s.samples.iter().map(|p| (p.frame as f64, f(p))).collect();
    let size = format!("2×{}×{}", s.size.0, s.size.1);
    let curves = [
        ("soak_rss.png", "resident memory, MiB", "RSS", pts(&|p| p.rss_mib)),
        (
            "soak_frame_time.png",
            "mean frame time, ms",
            "frame time",
            pts(&|p| p.frame_ms),
        ),
    ];
    for (k, (file, y, label, points)) in curves.into_iter().enumerate() {
        Plot {
            title: format!("bench live --soak: {label} every {} frames ({size})", s.every),
            x_label: "frame".into(),
            y_label: y.into(),
            series: vec![Series::new(label, points, palette(k))],
            ..Plot::default()
        }
        .write_png(&dir.join(file))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn growth_is_the_ends_and_the_slope() {
        let pts: Vec<(f64, f64)> = (0..100)
            .map(|i| (i as f64 * 100.0, 50.0 + 0.002 * i as f64 * 100.0))
            .collect();
        let g = Growth::of(&pts);
        assert!((g.slope_per_1000 - 2.0).abs() < 1e-9, "{g:?}");
        assert!((g.first - (50.0 + 0.2 * 4.5)).abs() < 1e-9, "{g:?}");
        assert!(g.last > g.first);
    }

    #[test]
    fn the_page_size_and_rss_are_read() {
        let p = page_size();
        assert!(p >= 4096 && p.is_power_of_two(), "{p}");
        assert!(rss_bytes(p).is_some_and(|b| b > 1 << 20));
    }
}
