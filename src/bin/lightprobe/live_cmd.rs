//! The live see-through commands: `sim-hmd` (the simulated HMD's
//! calibration set) and `render --live` / `view --live`.

use std::path::Path;

use anyhow::Result;

/// `lightprobe sim-hmd`.
pub fn sim_hmd(profile: &Path, out: &Path, views: usize, board: &str, stops: usize) -> Result<()> {
    let (sim, scene) = lightprobe::render::hmd::HmdProfile::read_sim(profile)?;
    let hmd = lightprobe::capture::sim_hmd(&sim, scene.as_deref())?;
    let board = lightprobe::calib::board::Board::parse(board)?;
    let globs = lightprobe::bench::hmdset::write_board_pairs(&hmd, &board, views, &out.join("boards"))?;
    let lists = lightprobe::bench::hmdset::write_brackets(&hmd, stops, &out.join("bracket"))?;
    println!("board pairs: --left '{}' --right '{}'", globs[0], globs[1]);
    println!("brackets: {} {}", lists[0].display(), lists[1].display());
    Ok(())
}

/// The live loop's flags (`render --live`, `view --live`).
#[derive(clap::Args, Clone, Debug)]
pub struct LiveArgs {
    /// Run the live see-through loop on the HMD's video instead of one
    /// capture's still frame.
    #[arg(long)]
    pub live: bool,
    /// The HMD profile of the live loop (default configs/hmd-sim.toml: the
    /// simulated stereo HMD).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Write each presented frame's eyes here (left/, right/ PNGs).
    #[arg(long)]
    pub out_dir: Option<std::path::PathBuf>,
    /// Write the JSON report (every frame's timings and registration) here.
    #[arg(long)]
    pub report: Option<std::path::PathBuf>,
    /// Run on a virtual clock (deterministic; the profile's
    /// `live.virtual_latency_ms` and `live.tracking_lag_frames`), not the
    /// real one. The simulated HMD only.
    #[arg(long)]
    pub virtual_clock: bool,
    /// Predict the marker pose forward to the present (constant velocity).
    #[arg(long)]
    pub predict: bool,
    /// The frame budget, Hz (overrides `live.target_hz`).
    #[arg(long)]
    pub target_hz: Option<f64>,
}

/// The newest complete capture in `dir`.
fn newest_capture(dir: &Path) -> Option<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| lightprobe::manifest::is_complete_capture(p))
        .collect();
    v.sort();
    v.pop()
}

/// What [`LiveLoop::new`](lightprobe::render::seethrough::run::LiveLoop::new)
/// is built from: the HMD profile, the model, and the inputs (source,
/// clock, tracker, illumination, feed, scorer). `render --live` and
/// `view --live` assemble it alike and differ in where the frames go.
#[cfg(feature = "gpu")]
pub struct Assembled {
    /// The HMD profile (with the flags' overrides).
    pub profile: lightprobe::render::hmd::HmdProfile,
    /// The object drawn on the marker.
    pub model: lightprobe::render::session::Model,
    /// The loop's inputs.
    pub inputs: lightprobe::render::seethrough::run::LiveInputs,
}

/// Assembles the live loop of `args` and `cmd` on `gpu`: the profile
/// (`--config`, default configs/hmd-sim.toml), its video source (`[video]`
/// cameras, or the simulated HMD with its `[sim.faults]`) and scorer, the
/// marker tracker, the starting illumination and the probe feed.
#[cfg(feature = "gpu")]
pub fn assemble(
    args: &LiveArgs,
    cmd: &crate::render_cmd::RenderCmd,
    gpu: &lightprobe::render::gpu::Gpu,
) -> Result<Assembled> {
    use anyhow::Context;
    use lightprobe::camera::video::{Clock, VideoSource};
    use lightprobe::render::hmd::HmdProfile;
    use lightprobe::render::live::{subscribe, watch, Illumination};
    use lightprobe::render::seethrough::run::{LiveInputs, Scorer};
    use lightprobe::render::session::Model;

    let path = args.config.clone().unwrap_or_else(|| "configs/hmd-sim.toml".into());
    let mut profile = HmdProfile::load(&path)
        .with_context(|| format!("the live loop's HMD profile {} (pass --config FILE)", path.display()))?;
    if args.predict {
        profile.live.predict = true;
    }
    if let Some(hz) = args.target_hz {
        profile.live.target_hz = hz;
    }
    profile.live.validate()?;
    let capture = match &cmd.capture {
        Some(c) => c.clone(),
        None => {
            let dir = cmd.watch.clone().unwrap_or_else(|| "captures".into());
            newest_capture(&dir).with_context(|| {
                format!(
                    "no complete capture in {} to light the objects: run `lightprobe capture` first, or pass --capture DIR",
                    dir.display()
                )
            })?
        }
    };
    let clock = if args.virtual_clock {
        Clock::new_virtual()
    } else {
        Clock::Monotonic
    };
    let (source, scorer): (Box<dyn VideoSource>, Option<Scorer>) = match (&profile.video, &profile.sim) {
        (Some(v), _) => {
            anyhow::ensure!(
                !args.virtual_clock,
                "--virtual-clock is for the simulated HMD; real cameras run on CLOCK_MONOTONIC"
            );
            (Box::new(lightprobe::camera::v4l2::V4l2Video::open(v)?), None)
        }
        (None, Some(sim)) => {
            let hmd = lightprobe::capture::sim_hmd(sim, profile.scene.as_deref())?;
            let gpu_sim = lightprobe::render::simhmd::GpuSimHmd::new(gpu, hmd)?;
            let mut source = lightprobe::render::simhmd::SimHmdSource::new(gpu_sim, clock.clone());
            if let Some(r) = sim.faults.stall_range() {
                source = source.with_stall(r);
            }
            if let Some(r) = sim.faults.disconnect_range() {
                source = source.with_disconnect(r);
            }
            // Scoring only: the simulator's truth, on the source's time.
            let scorer = source.scorer();
            (Box::new(source), Some(scorer))
        }
        (None, None) => anyhow::bail!(
            "{}: no [video] cameras and no [sim] HMD: configure one of them",
            path.display()
        ),
    };
    let tracker = tracker(&profile)?;
    let illumination = Illumination::load(&capture, Some(cmd.glossy_exponent))?;
    let feed = match (&cmd.watch, &cmd.subscribe) {
        (Some(d), _) => Some(watch(
            d.clone(),
            Some(cmd.glossy_exponent),
            std::time::Duration::from_millis(100),
            false,
        )),
        (None, Some(s)) => Some(subscribe(s.clone(), Some(cmd.glossy_exponent))?),
        (None, None) => None,
    };
    let model = Model::load(cmd.mesh.as_deref())?;
    let inputs = LiveInputs {
        source,
        clock,
        tracker,
        fixed_pose: None,
        illumination,
        feed,
        scorer,
        out_dir: args.out_dir.clone(),
        slow_sample_ms: 0.0,
    };
    Ok(Assembled { profile, model, inputs })
}

#[cfg(feature = "gpu")]
/// Writes `report` (JSON) to `--report FILE` when given.
pub fn write_report(args: &LiveArgs, report: &impl serde::Serialize) -> Result<()> {
    if let Some(p) = &args.report {
        let json = serde_json::to_vec_pretty(report)?;
        lightprobe::io::atomic::write_atomic(p, &json)?;
    }
    Ok(())
}

/// `lightprobe render --live`: the loop headless for `frames` frames.
#[cfg(feature = "gpu")]
pub fn render_live(args: &LiveArgs, cmd: &crate::render_cmd::RenderCmd) -> Result<()> {
    use lightprobe::render::gpu::Gpu;
    use lightprobe::render::seethrough::run::LiveLoop;

    let frames = cmd.frames.unwrap_or(300) as u64;
    anyhow::ensure!((1..=1_000_000).contains(&frames), "--frames must be 1 to 1000000");
    let gpu = Gpu::headless()?;
    let Assembled { profile, model, inputs } = assemble(args, cmd, &gpu)?;
    let mut lp = LiveLoop::new(&gpu, &profile, &model, inputs)?;
    let report = lp.run(frames)?;
    write_report(args, &report)?;
    println!("{}", report.summary());
    if let Some(p) = &args.report {
        println!("report: {}", p.display());
    }
    Ok(())
}

/// The marker tracker of the profile's left eye.
#[cfg(feature = "opencv")]
fn tracker(
    profile: &lightprobe::render::hmd::HmdProfile,
) -> Result<Option<Box<dyn lightprobe::render::seethrough::PoseTracker>>> {
    let m = profile.measured.as_ref().context_missing()?;
    Ok(Some(Box::new(
        lightprobe::render::seethrough::track::ArucoTracker::new(m.cameras[0].clone(), &profile.live.marker)?,
    )))
}

/// Without OpenCV there is no tracker.
#[cfg(not(feature = "opencv"))]
fn tracker(
    _: &lightprobe::render::hmd::HmdProfile,
) -> Result<Option<Box<dyn lightprobe::render::seethrough::PoseTracker>>> {
    anyhow::bail!("marker tracking needs OpenCV: build lightprobe with the opencv feature")
}

/// A profile without [cameras] cannot be tracked through.
#[cfg(feature = "opencv")]
trait ContextMissing<T> {
    fn context_missing(self) -> Result<T>;
}

#[cfg(feature = "opencv")]
impl<T> ContextMissing<T> for Option<T> {
    fn context_missing(self) -> Result<T> {
        self.ok_or_else(|| anyhow::anyhow!("the HMD profile has no [cameras]: calibrate the eyes first"))
    }
}
