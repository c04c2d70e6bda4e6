//! The `lightprobe` command line. Thin: parsing, progress bars and exit codes;
//! the work is in the library.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use lightprobe::bracket::latency::measure_latency;
use lightprobe::bracket::{Progress, Roi};
use lightprobe::capture::{keep_bracket, open_camera, run_capture, shoot_bracket, CaptureOptions};
use lightprobe::config::Config;
use lightprobe::error::ConfigError;

#[cfg(feature = "gpu")]
mod bench_live_cmd;
#[cfg(feature = "opencv")]
mod calib_cmd;
mod hdr_cmd;
mod illum_cmd;
mod live_cmd;
#[cfg(feature = "gpu")]
mod render_cmd;
#[cfg(feature = "gpu")]
mod render_session;
mod serve_cmd;
mod sim_uvc_cmd;
#[cfg(feature = "gpu")]
mod view_cmd;
#[cfg(feature = "gpu")]
mod view_live;

/// The default config, built in so that `lightprobe capture` works anywhere.
const DEFAULT_CONFIG: &str = include_str!("../../../configs/sim.toml");

#[derive(Parser)]
#[command(
    name = "lightprobe",
    version,
    about = "Light-probe capture, HDR and camera calibration for AR lighting"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Bracket a light probe into a capture folder (default: the simulated camera).
    Capture {
        /// Config file (default: the built-in configs/sim.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Folder that receives the capture folder (default: output.dir, `captures`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Derive the stops from a metering frame instead of the config's list.
        #[arg(long)]
        auto: bool,
        /// Keep the frames and manifest only: no HDR merge or probe (merge later
        /// with `lightprobe merge --list <capture>/manifest.json`).
        #[arg(long)]
        bracket_only: bool,
        /// A name for the capture, kept in its manifest.
        #[arg(long)]
        label: Option<String>,
        /// Where the probe stands, X,Y,Z in metres (the probe's frame), instead
        /// of the config's probe.position_m.
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        position: Option<Vec<f64>>,
    },
    /// Measure how many frames an exposure change takes to land, and store it in the profile.
    MeasureLatency {
        /// Config file (default: the built-in configs/sim.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Switches to time.
        #[arg(long, default_value_t = 6)]
        trials: u32,
        /// Profile file to write (default: camera.profile_file from the config).
        #[arg(long)]
        write_profile: Option<PathBuf>,
    },
    /// Recover the camera response curve from an exposure list or manifest.
    Response(hdr_cmd::ResponseCmd),
    /// Merge an exposure stack into an HDR radiance map (with variance and flag channels).
    Merge(hdr_cmd::MergeCmd),
    /// Unwrap a mirror-ball radiance map into an environment map.
    Unwrap(illum_cmd::UnwrapCmd),
    /// SH irradiance (order chosen by an error budget), the diffuse map and the dominant lights.
    Prefilter(illum_cmd::PrefilterCmd),
    /// Extract the dominant lights of an environment map into lights.json.
    Lights(illum_cmd::LightsCmd),
    /// Render a mesh lit by a capture's probe into its frame, headless, to PNG.
    #[cfg(feature = "gpu")]
    Render(render_cmd::RenderCmd),
    /// The same scene as `render`, live in a window (X11).
    #[cfg(feature = "gpu")]
    View(render_cmd::RenderCmd),
    /// Run the daemon: the NDJSON API on a Unix socket, captures queued one at a time.
    Serve(serve_cmd::ServeCmd),
    /// Serve the simulated camera as a UVC webcam on this machine's USB/IP bus (`--attach`).
    SimUvc(sim_uvc_cmd::SimUvcCmd),
    /// Talk to the daemon (status, capture, list, get, cancel, subscribe).
    Ctl(serve_cmd::CtlCmd),
    /// The V4L2 cameras sysfs shows, each with its USB device, and the USB
    /// bus as libusb sees it: what `service.camera_usb` can watch.
    Devices {
        /// One JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Fit the probe camera → HMD camera radiance transfer (3×3 and scale)
    /// from the same grey card or chart photographed by both.
    Colour {
        /// Patch means in the probe camera's units (CSV rows r,g,b).
        #[arg(long)]
        probe: PathBuf,
        /// The same patches in the HMD camera's units.
        #[arg(long)]
        hmd: PathBuf,
        /// Output JSON (for `render --colour`).
        #[arg(long, default_value = "colour.json")]
        out: PathBuf,
    },
    /// Calibrate camera intrinsics from board images (or live), with uncertainty.
    #[cfg(feature = "opencv")]
    Calibrate(calib_cmd::CalibrateCmd),
    /// Calibrate the extrinsics between an HMD's two cameras.
    #[cfg(feature = "opencv")]
    Stereo(calib_cmd::StereoCmd),
    /// Photograph the simulated HMD's calibration set: stereo board pairs
    /// (for `stereo`) and a still bracket of each eye (for `response`).
    SimHmd {
        /// The HMD profile whose [sim] to photograph.
        #[arg(long, default_value = "configs/hmd-sim.toml")]
        profile: PathBuf,
        /// Output folder: boards/{left,right}/board-NN.png, bracket/{left,right}/list.txt.
        #[arg(long)]
        out: PathBuf,
        /// Board pairs.
        #[arg(long, default_value_t = 24)]
        views: usize,
        /// The board held up (as for calibrate).
        #[arg(long, default_value = "chessboard:9x6:0.015")]
        board: String,
        /// Bracket frames, a stop apart around the streaming exposure.
        #[arg(long, default_value_t = 7)]
        stops: usize,
    },
    /// Print speed-against-accuracy tables for a stage.
    Bench {
        #[command(subcommand)]
        stage: BenchStage,
    },
}

#[derive(Subcommand)]
enum BenchStage {
    /// Bracket time against the physical minimum, for settle counts 0–6.
    Bracket {
        /// Pace the simulator in real time, as a real camera would (slow: ~6 s a row).
        #[arg(long)]
        realtime: bool,
        /// Frame width (height is 3/4 of it).
        #[arg(long, default_value_t = 1280)]
        width: u32,
        /// Folder for report.md.
        #[arg(long, default_value = "target/bench-bracket")]
        out: PathBuf,
    },
    /// Calibration: detectors against corner error and time, views against parameter error.
    #[cfg(feature = "opencv")]
    Calib {
        /// Folder for the plot, 20 simulated views and truth.json (for tools/bench-calib).
        #[arg(long, default_value = "target/bench-calib/sim")]
        out: PathBuf,
    },
    /// Response samples against curve error and time, stops against SNR, hat against noise-optimal weights.
    Hdr {
        /// Folder for the PNG plots and report.md.
        #[arg(long, default_value = "target/bench-hdr-stage")]
        plots: PathBuf,
    },
    /// Illumination on the shared maps: SH order against irradiance error and projection time, glossy cube size.
    Illum {
        /// Folder for the PNG plot.
        #[arg(long, default_value = "target/bench-illum")]
        out: PathBuf,
    },
    /// The whole chain: default captures at two sizes, with and without the sun's ND stop, timed and scored against the truth.
    Pipeline {
        /// Folder for the captures and report.md.
        #[arg(long, default_value = "target/bench-pipeline")]
        out: PathBuf,
    },
    /// The live see-through loop on the simulated HMD: fps, latency, stages and registration for samples × shadow lights, or a soak.
    #[cfg(feature = "gpu")]
    Live(bench_live_cmd::BenchLiveArgs),
    /// The simulator: ms per frame, exact sensor against fast, and what each step of the exact one costs.
    Sim {
        /// Frames timed per exposure and sampler (the best and the median are reported).
        #[arg(long, default_value_t = 9)]
        frames: usize,
        /// Folder for report.md.
        #[arg(long, default_value = "target/bench-sim")]
        out: PathBuf,
    },
}

/// Prints a benchmark's table and writes it as `dir/report.md`, stamped
/// with the commit.
fn report(dir: &Path, title: &str, table: &str) -> Result<(), lightprobe::Error> {
    print!("{table}");
    let path = lightprobe::bench::report::write_report(dir, title, table)?;
    eprintln!("report: {}", path.display());
    Ok(())
}

pub(crate) fn load_config(path: Option<&Path>) -> Result<Config> {
    Ok(match path {
        Some(p) => Config::load(p)?,
        None => Config::parse(DEFAULT_CONFIG, Path::new("configs/sim.toml (built in)")).map(|mut c| {
            c.base_dir = PathBuf::from(".");
            c
        })?,
    })
}

pub(crate) fn progress_bar() -> ProgressBar {
    let pb = ProgressBar::new(0);
    if !std::io::stderr().is_terminal() {
        pb.set_draw_target(ProgressDrawTarget::hidden());
    }
    pb.set_style(
        ProgressStyle::with_template("{spinner} [{bar:30}] stop {pos}/{len}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb
}

fn capture(
    config: Option<PathBuf>,
    out: Option<PathBuf>,
    auto: bool,
    bracket_only: bool,
    label: Option<String>,
    position: Option<Vec<f64>>,
) -> Result<()> {
    let position_m = match position.as_deref() {
        None => None,
        Some(&[x, y, z]) if [x, y, z].iter().all(|v| v.is_finite()) => Some([x, y, z]),
        Some(p) => anyhow::bail!("--position takes X,Y,Z: three finite numbers in metres (got {p:?})"),
    };
    if label
        .as_ref()
        .is_some_and(|l| l.chars().count() > 200 || l.chars().any(char::is_control))
    {
        anyhow::bail!("--label must be at most 200 characters, none of them control characters");
    }
    let cfg = load_config(config.as_deref())?;
    let out = out.unwrap_or_else(|| cfg.output.dir.clone());
    tracing::info!(backend = ?cfg.camera.backend, "opening camera");
    let opened = open_camera(&cfg)?;
    let pb = progress_bar();
    let mut on_progress = |p: Progress| match p {
        Progress::Stop {
            index, total, label, ..
        } => {
            pb.set_length(total as u64);
            pb.set_position(index as u64);
            pb.set_message(label);
        }
        Progress::Kept(_) => pb.tick(),
    };
    let opts = CaptureOptions {
        auto: auto || cfg.bracket.auto,
        cancel: None,
        progress: &mut on_progress,
        label,
        position_m,
    };
    let summary = if bracket_only {
        keep_bracket(shoot_bracket(&cfg, opened, &out, opts)?)?
    } else {
        run_capture(&cfg, opened, &out, opts)?
    };
    pb.finish_and_clear();
    let m = &summary.manifest;
    for w in &m.warnings {
        tracing::warn!("{w}");
    }
    println!(
        "{}: {} frames in {} stops, {:.2} s wall (physical minimum {:.2} s)",
        summary.dir.display(),
        m.frames.len(),
        m.frames.iter().map(|f| f.stop).max().map_or(0, |s| s + 1),
        m.timing.wall_s,
        m.timing.physical_min_s
    );
    Ok(())
}

fn latency(config: Option<PathBuf>, trials: u32, write_profile: Option<PathBuf>) -> Result<()> {
    let cfg = load_config(config.as_deref())?;
    let mut opened = open_camera(&cfg)?;
    // The config's ball circle, else the whole frame (never the simulator's truth).
    let roi = cfg.probe.ball_circle.map(|[cx, cy, r]| Roi { cx, cy, r });
    let report = measure_latency(opened.camera.as_mut(), roi, trials)?;
    println!(
        "settle_frames = {} (stale frames per trial {:?}, exposures {} / {}, levels {:.1} / {:.1})",
        report.settle_frames,
        report.per_trial,
        report.exposures.0,
        report.exposures.1,
        report.levels.0,
        report.levels.1
    );
    let target = write_profile.or(cfg.camera.profile_file.as_ref().map(|p| cfg.resolve(p)));
    if let Some(path) = target {
        let mut profile = cfg.camera_profile()?;
        profile.settle_frames = report.settle_frames;
        profile.settle_measured = true;
        let text = toml::to_string_pretty(&profile).context("serialising the profile")?;
        lightprobe::io::atomic::write_atomic(&path, text.as_bytes())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// OpenBLAS, linked through OpenCV's core, starts one busy-waiting worker
/// per core when it loads, before `main`. On the 2-core machines this runs on
/// they took ~40% of the CPU from lightprobe's own thread pool for the first
/// ~0.1 s of every command (measured: `prefilter` 0.14–0.15 s, 0.10–0.11 s
/// with one BLAS thread). lightprobe never needs parallel BLAS, so unless the
/// user chose a count, it re-executes itself once with
/// `OPENBLAS_NUM_THREADS=1`, which the library reads as it loads. If the
/// re-exec fails, it carries on as it is.
#[cfg(feature = "opencv")]
fn single_threaded_blas() {
    use std::os::unix::process::CommandExt;
    if std::env::var_os("OPENBLAS_NUM_THREADS").is_some() {
        return;
    }
    if let Ok(exe) = std::env::current_exe() {
        let err = std::process::Command::new(exe)
            .args(std::env::args_os().skip(1))
            .env("OPENBLAS_NUM_THREADS", "1")
            .exec();
        tracing::debug!("could not re-execute with OPENBLAS_NUM_THREADS=1: {err}");
    }
}

fn main() -> ExitCode {
    #[cfg(feature = "opencv")]
    single_threaded_blas();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        // Colour codes only on a terminal: none in a pipe, a file or the journal.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Capture {
            config,
            out,
            auto,
            bracket_only,
            label,
            position,
        } => capture(config, out, auto, bracket_only, label, position),
        Command::MeasureLatency {
            config,
            trials,
            write_profile,
        } => latency(config, trials, write_profile),
        Command::Response(cmd) => hdr_cmd::response(cmd),
        Command::Bench {
            stage: BenchStage::Hdr { plots },
        } => lightprobe::bench::hdr::run(&plots)
            .map(|b| lightprobe::bench::hdr::table(&b))
            .and_then(|t| report(&plots, "lightprobe bench hdr", &t))
            .map_err(Into::into),
        Command::Bench {
            stage: BenchStage::Illum { out },
        } => lightprobe::bench::illum::run(&out)
            .map(|b| lightprobe::bench::illum::table(&b))
            .and_then(|t| report(&out, "lightprobe bench illum", &t))
            .map_err(Into::into),
        Command::Bench {
            stage: BenchStage::Pipeline { out },
        } => lightprobe::bench::pipeline::run(&out)
            .map(|b| lightprobe::bench::pipeline::table(&b))
            .and_then(|t| report(&out, "lightprobe bench pipeline", &t))
            .map_err(Into::into),
        Command::Bench {
            stage: BenchStage::Sim { frames, out },
        } => lightprobe::bench::sim::run(frames)
            .map(|b| lightprobe::bench::sim::table(&b))
            .and_then(|t| report(&out, "lightprobe bench sim", &t))
            .map_err(Into::into),
        #[cfg(feature = "gpu")]
        Command::Bench {
            stage: BenchStage::Live(a),
        } => bench_live_cmd::bench_live(a),
        Command::Merge(cmd) => hdr_cmd::merge(cmd),
        Command::Prefilter(cmd) => illum_cmd::prefilter(cmd),
        Command::Unwrap(cmd) => illum_cmd::unwrap(cmd),
        Command::Lights(cmd) => illum_cmd::lights(cmd),
        #[cfg(feature = "gpu")]
        Command::Render(cmd) => render_cmd::render(cmd),
        #[cfg(feature = "gpu")]
        Command::View(cmd) => view_cmd::view(cmd),
        Command::Colour { probe, hmd, out } => colour(&probe, &hmd, &out),
        Command::Serve(cmd) => serve_cmd::serve(cmd),
        Command::Ctl(cmd) => serve_cmd::ctl(cmd),
        Command::SimUvc(cmd) => sim_uvc_cmd::sim_uvc(cmd),
        Command::Devices { json } => serve_cmd::devices(json),
        #[cfg(feature = "opencv")]
        Command::Bench {
            stage: BenchStage::Calib { out },
        } => lightprobe::bench::calib::run(&out)
            .map(|b| lightprobe::bench::calib::table(&b))
            .and_then(|t| report(&out, "lightprobe bench calib", &t))
            .map_err(Into::into),
        #[cfg(feature = "opencv")]
        Command::Calibrate(cmd) => calib_cmd::calibrate(cmd),
        #[cfg(feature = "opencv")]
        Command::Stereo(cmd) => calib_cmd::stereo(cmd),
        Command::SimHmd {
            profile,
            out,
            views,
            board,
            stops,
        } => live_cmd::sim_hmd(&profile, &out, views, &board, stops),
        Command::Bench {
            stage: BenchStage::Bracket { realtime, width, out },
        } => lightprobe::bench::bracket::run(realtime, width, width * 3 / 4)
            .map(|rows| lightprobe::bench::bracket::table(&rows))
            .and_then(|t| report(&out, "lightprobe bench bracket", &t))
            .map_err(Into::into),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            exit_code(&e)
        }
    }
}

/// `EX_CONFIG` (sysexits.h): the configuration is wrong. The unit's
/// `RestartPreventExitStatus=78` keeps systemd from restarting a daemon
/// whose config has a typo in a loop.
const EX_CONFIG: u8 = 78;

/// 78 for a config error (a [`ConfigError`] anywhere in the chain, also
/// inside a stage's [`lightprobe::Error::Config`]), else 1.
fn exit_code(e: &anyhow::Error) -> ExitCode {
    let config = e.chain().any(|c| {
        c.downcast_ref::<ConfigError>().is_some()
            || matches!(
                c.downcast_ref::<lightprobe::Error>(),
                Some(lightprobe::Error::Config(_))
            )
    });
    if config {
        ExitCode::from(EX_CONFIG)
    } else {
        ExitCode::FAILURE
    }
}

/// `lightprobe colour`: fits and writes the probe → HMD radiance transfer.
fn colour(probe: &std::path::Path, hmd: &std::path::Path, out: &std::path::Path) -> anyhow::Result<()> {
    use lightprobe::render::colour::{read_patches, ColourTransfer};
    let t = ColourTransfer::fit(&read_patches(probe)?, &read_patches(hmd)?)?;
    t.write(out)?;
    println!(
        "{} fit over {} patches: scale {:.6}, residual {:.3}%; wrote {}",
        t.model,
        t.patches,
        t.scale,
        100.0 * t.rms_relative,
        out.display()
    );
    Ok(())
}
