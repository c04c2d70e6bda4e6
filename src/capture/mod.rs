//! `lightprobe capture`: one bracket from one camera into one capture folder.
//!
//! In: a [`Config`]. Out: `<out>/<name>/` with `frames/*.png` and
//! `manifest.json`. The folder is built as `<out>/.staging-<name>` and renamed
//! into place only when every frame and the manifest are written; a failed
//! capture is renamed to `<name>.failed` with `status: "failed"` and the
//! error in its manifest, so nothing half-written ever looks complete.
//!
//! Two stages, which the daemon runs on two threads ([`crate::service`]):
//! [`shoot_bracket`] (the camera; frames written by a writer thread behind a
//! bounded channel) and [`process_shot`] (HDR, illumination, preview, the
//! rename). [`run_capture`] runs both in turn.

pub mod aim;
pub mod calibrate;
pub mod placement;
#[cfg(feature = "gpu")]
pub mod preview;
pub mod probe;
pub mod rig;
mod simulated;
pub mod thumbnail;
pub mod truth;

pub use simulated::{
    hmd_scene, sim_camera, sim_camera_and_environment, sim_hmd, sim_hmd_unmarked, sim_uvc_options, BUILTIN_SCENE,
};

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Instant, SystemTime};

use crate::bracket::auto::auto_plan;
use crate::bracket::{
    execute_bracket, plan_bracket, ExecOptions, KeptFrame, Linearizer, Plan, Progress, RequestedStop, Roi, SettleCheck,
};
use crate::camera::sim::SimTruth;
use crate::camera::Camera;
use crate::config::{CameraProfile, Config};
use crate::error::{ConfigError, Error};
use crate::io::png::write_frame_png;
use crate::manifest::{iso8601, FrameRecord, Manifest, ProbePose, Status, Timing};
use crate::units::{nd_transmission, parse_exposure};

/// An opened camera and what the simulator knows about it.
pub struct OpenedCamera {
    /// The camera; the capture thread owns it.
    pub camera: Box<dyn Camera>,
    /// Ground truth when simulated.
    pub truth: Option<SimTruth>,
}

/// Opens the camera the config names, on a [`rig::Rig`] of its own: a
/// DSLR's shutter port is opened now and closed with the camera, and an ND
/// filter fitted by hand is asked for on the terminal. A daemon keeps one
/// rig for its life instead ([`rig::Rig::open_camera`]).
pub fn open_camera(cfg: &Config) -> Result<OpenedCamera, Error> {
    rig::Rig::default().open_camera(cfg, rig::terminal_operator())
}

/// The inverse response named by the profile, for the settle ratio check:
/// `srgb`, `linear` or a response CSV. It is what the rig assumes or
/// measured, never the simulator's truth.
pub fn profile_linearizer(profile: &CameraProfile, bits: u8, cfg: &Config) -> Result<Option<Linearizer>, Error> {
    match profile.response.as_deref() {
        None => Ok(None),
        Some("srgb") => Ok(Some(Linearizer::srgb(bits))),
        Some("linear") => Ok(Some(Linearizer::linear(bits))),
        Some("sim") => Err(ConfigError::invalid(
            "profile.response",
            "\"sim\" is not a response (the pipeline does not read the simulator's truth): use \"srgb\" \
             (the simulator's default curve and a webcam's), \"linear\", or a response.csv from a capture",
        )
        .into()),
        Some(csv) => Ok(Some(read_response_csv(&cfg.resolve(Path::new(csv)), bits)?)),
    }
}

/// Reads DESIGN.md's response CSV (`code,r,g,b`, g = ln exposure) as the
/// settle check's linearizer (exposure = exp g).
pub fn read_response_csv(path: &Path, bits: u8) -> Result<Linearizer, Error> {
    let r = crate::hdr::Response::read_csv(path)?;
    if r.bits != bits {
        return Err(Error::bad_input(
            path,
            format!("a {}-bit response, but the camera delivers {bits}-bit frames", r.bits),
        ));
    }
    Ok(Linearizer {
        table: r.log_exposure.map(|g| g.iter().map(|v| v.exp()).collect()),
    })
}

/// Requested stops from the config's fixed plan.
pub fn requested_stops(cfg: &Config) -> Result<Vec<RequestedStop>, Error> {
    let mut v = Vec::new();
    for (i, s) in cfg.bracket.stops.iter().enumerate() {
        let exposure = parse_exposure(s).map_err(|m| ConfigError::invalid(format!("bracket.stops[{i}]"), m))?;
        v.push(RequestedStop { exposure, od: 0.0 });
    }
    for (i, s) in cfg.bracket.nd_stops.iter().enumerate() {
        let exposure = parse_exposure(&s.exposure)
            .map_err(|m| ConfigError::invalid(format!("bracket.nd_stops[{i}].exposure"), m))?;
        v.push(RequestedStop { exposure, od: s.od });
    }
    Ok(v)
}

/// Options for one capture.
pub struct CaptureOptions<'a> {
    /// Derive the plan from metering frames.
    pub auto: bool,
    /// Cancellation flag.
    pub cancel: Option<&'a AtomicBool>,
    /// Progress callback.
    pub progress: &'a mut dyn FnMut(Progress<'_>),
    /// The operator's name for the capture, kept in its manifest.
    pub label: Option<String>,
    /// Where the probe stands (metres, the probe's frame) instead of the
    /// config's `probe.position_m`.
    pub position_m: Option<[f64; 3]>,
}

/// A finished capture.
pub struct CaptureSummary {
    /// The capture folder.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
}

fn unique_name(out: &Path, base: &str) -> String {
    let mut name = base.to_string();
    let mut i = 1;
    while out.join(&name).exists()
        || out.join(format!(".staging-{name}")).exists()
        || out.join(format!("{name}.failed")).exists()
    {
        i += 1;
        name = format!("{base}-{i}");
    }
    name
}

/// Runs one capture with an already opened camera: [`shoot_bracket`] then
/// [`process_shot`].
pub fn run_capture(
    cfg: &Config,
    opened: OpenedCamera,
    out: &Path,
    opts: CaptureOptions<'_>,
) -> Result<CaptureSummary, Error> {
    let shot = shoot_bracket(cfg, opened, out, opts)?;
    process_shot(cfg, shot)
}

/// A bracket shot and written into its staging folder, the camera let go:
/// what the processing stage (HDR → illumination → preview) takes. The
/// daemon hands it from the capture thread to its processing thread.
pub struct Shot {
    name: String,
    out: PathBuf,
    staging: PathBuf,
    manifest: Manifest,
    truth: Option<SimTruth>,
    started_at: Instant,
}

impl Shot {
    /// The capture's folder name (`capture-<time>-<camera>`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Marks the staged capture failed (`<name>.failed`, the error in its
    /// manifest) and returns the error.
    pub fn fail(mut self, e: Error) -> Error {
        self.manifest.error = Some(e.to_string());
        self.manifest.timing.wall_s = self.started_at.elapsed().as_secs_f64();
        let failed = self.out.join(format!("{}.failed", self.name));
        // Best effort: the original error matters more than these.
        let _ = self.manifest.write(&self.staging);
        let _ = crate::io::atomic::rename_dir(&self.staging, &failed);
        tracing::error!(folder = %failed.display(), "capture failed: {e}");
        e
    }
}

/// The camera stage: plans and shoots the bracket into
/// `<out>/.staging-<name>/frames/`, encoding and writing each frame on a
/// writer thread fed through a bounded channel ([`FRAME_QUEUE`] frames), so
/// a slow disk holds the camera back rather than filling memory. On failure
/// the staging folder becomes `<name>.failed`.
pub fn shoot_bracket(cfg: &Config, opened: OpenedCamera, out: &Path, opts: CaptureOptions<'_>) -> Result<Shot, Error> {
    let OpenedCamera { mut camera, truth } = opened;
    std::fs::create_dir_all(out).map_err(|e| Error::io("cannot create output folder", out, e))?;
    let started = SystemTime::now();
    let stamp: String = iso8601(started).chars().filter(|c| c.is_ascii_alphanumeric()).collect();
    let name = unique_name(out, &crate::manifest::capture_folder_name(&stamp, &camera.info().id));
    let staging = out.join(format!(".staging-{name}"));
    let frames_dir = staging.join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(|e| Error::io("cannot create", &frames_dir, e))?;

    let profile = cfg.camera_profile()?;
    let lin = profile_linearizer(&profile, camera.info().bit_depth, cfg)?;
    let circle = cfg.probe.ball_circle;
    let roi = circle.map(|[cx, cy, r]| Roi { cx, cy, r });
    let exec = ExecOptions {
        settle_frames: profile.settle_frames,
        window: cfg.bracket.settle_window,
        check: SettleCheck {
            mains_hz: cfg.bracket.mains_hz,
            linearizer: lin.as_ref(),
        },
        roi,
        clip: cfg.bracket.auto_limits.clip_level,
        dark: cfg.bracket.auto_limits.noise_floor,
        cancel: opts.cancel,
    };
    let mut manifest = Manifest {
        format: "lightprobe-capture/1".into(),
        status: Status::Failed,
        error: None,
        created_utc: iso8601(started),
        lightprobe_version: env!("CARGO_PKG_VERSION").into(),
        camera: serde_json::to_value(camera.info()).unwrap_or_default(),
        profile: serde_json::to_value(&profile).unwrap_or_default(),
        f_number: cfg.bracket.f_number,
        plan: serde_json::Value::Null,
        frames: Vec::new(),
        warnings: Vec::new(),
        probe: ProbePose {
            frame: cfg.probe.frame,
            position_m: opts.position_m.unwrap_or(cfg.probe.position_m),
            orientation_deg: cfg.probe.orientation_deg,
            ball_diameter_m: cfg.probe.ball_diameter_m,
            ball_circle: circle,
            source: "config".into(),
            reflectance: None,
            reflectance_source: None,
            pose_source: None,
            position_source: opts.position_m.map(|_| "operator".into()),
            intrinsics_source: None,
            ball_cam_m: None,
            world_from_cam_rvec: None,
        },
        timing: Timing::default(),
        label: opts.label.clone(),
        hdr: None,
    };
    if !profile.settle_measured && !camera.info().on_demand {
        manifest.warnings.push(format!(
            "settle_frames = {} is assumed, not measured: run `lightprobe measure-latency`",
            profile.settle_frames
        ));
    }
    let started_at = Instant::now();
    let result = shoot(
        cfg,
        camera.as_mut(),
        &exec,
        opts,
        &frames_dir,
        &mut manifest,
        roi.is_some(),
    );
    let shot = Shot {
        name,
        out: out.to_path_buf(),
        staging,
        manifest,
        truth,
        started_at,
    };
    match result {
        Ok(()) => Ok(shot),
        Err(e) => Err(shot.fail(e)),
    }
}

/// The processing stage: the HDR outputs, the probe's maps and preview, the
/// manifest, and the rename into place (or `<name>.failed`).
pub fn process_shot(cfg: &Config, mut shot: Shot) -> Result<CaptureSummary, Error> {
    // The truth goes to truth.exr / truth.json only, and only when asked.
    let staging = shot.staging.clone();
    let truth = shot.truth.clone().filter(|_| cfg.output.write_truth);
    let compression = cfg.output.exr_compression;
    let result = write_hdr(&staging, &mut shot.manifest, truth.as_ref(), compression).and_then(|map| match map {
        Some(m) => probe::write_probe(&staging, &m, &mut shot.manifest, cfg),
        None => Ok(()),
    });
    if let Err(e) = result {
        return Err(shot.fail(e));
    }
    finish(shot)
}

/// Keeps a shot as it was shot: the frames and the manifest, no HDR merge
/// and no probe (`lightprobe capture --bracket-only`; merge it later with
/// `lightprobe merge --list <capture>/manifest.json`).
pub fn keep_bracket(mut shot: Shot) -> Result<CaptureSummary, Error> {
    shot.manifest
        .warnings
        .push("bracket only: no HDR merge or probe; merge with `lightprobe merge --list manifest.json`".into());
    finish(shot)
}

/// Marks the shot complete and moves its folder into place.
fn finish(mut shot: Shot) -> Result<CaptureSummary, Error> {
    let staging = shot.staging.clone();
    shot.manifest.timing.wall_s = shot.started_at.elapsed().as_secs_f64();
    shot.manifest.status = Status::Complete;
    if let Err(e) = shot.manifest.write(&staging) {
        return Err(shot.fail(e));
    }
    let dir = shot.out.join(&shot.name);
    match crate::io::atomic::rename_dir(&staging, &dir) {
        Ok(()) => Ok(CaptureSummary {
            dir,
            manifest: shot.manifest,
        }),
        Err(e) => Err(shot.fail(e)),
    }
}

fn shoot(
    cfg: &Config,
    camera: &mut dyn Camera,
    exec: &ExecOptions<'_>,
    opts: CaptureOptions<'_>,
    frames_dir: &Path,
    manifest: &mut Manifest,
    has_roi: bool,
) -> Result<(), Error> {
    let mut decisions = Vec::new();
    let requested = if opts.auto {
        let note = if has_roi {
            "the ball"
        } else {
            "the whole frame (no ball circle configured)"
        };
        let a = auto_plan(camera, exec, &cfg.bracket.auto_limits, note)?;
        decisions = a.decisions;
        manifest.warnings.extend(a.warnings);
        a.stops
    } else {
        decisions.push(format!("fixed plan from the config: {}", cfg.bracket.stops.join(", ")));
        requested_stops(cfg)?
    };
    let info = camera.info().clone();
    let mut plan: Plan = plan_bracket(
        &requested,
        &info.limits,
        cfg.bracket.gain,
        cfg.bracket.frames_per_stop,
        info.on_demand,
    );
    plan.decisions.splice(0..0, decisions);
    if plan.stops.is_empty() {
        return Err(ConfigError::invalid(
            "bracket.stops",
            format!("no stop can be shot on this camera: {}", plan.warnings.join("; ")),
        )
        .into());
    }
    manifest.warnings.extend(plan.warnings.iter().cloned());
    manifest.warnings.extend(
        plan.stops
            .iter()
            .flat_map(|s| s.warnings.iter().map(move |w| format!("{}: {w}", s.label()))),
    );
    manifest.plan = serde_json::to_value(&plan).unwrap_or_default();
    let mut records = Vec::new();
    let (to_writer, frames) = crossbeam_channel::bounded::<(PathBuf, crate::image::Frame)>(FRAME_QUEUE);
    let (report, written) = std::thread::scope(|scope| {
        let writer = scope.spawn(move || -> Result<(), Error> {
            for (path, frame) in frames {
                write_frame_png(&path, &frame)?;
            }
            Ok(())
        });
        let report = execute_bracket(
            camera,
            &plan,
            exec,
            &mut |k: KeptFrame| frame_record(cfg, &plan, frames_dir, k, &mut records, &to_writer),
            opts.progress,
        );
        drop(to_writer);
        let written = writer
            .join()
            .unwrap_or_else(|_| Err(Error::bad_input(frames_dir, "the frame writer panicked")));
        (report, written)
    });
    manifest.frames = records;
    // A writer's failure (a full disk) is the cause; the bracket then saw
    // only its closed channel.
    written?;
    let report = report?;
    manifest.warnings.extend(report.warnings);
    manifest.timing.physical_min_s = report.physical_min.as_secs_f64();
    manifest.timing.frames_read = report.frames_read;
    Ok(())
}

/// Frames waiting for the writer thread: at most this many are held in
/// memory; beyond it the camera waits.
pub const FRAME_QUEUE: usize = 4;

/// Records a kept frame and sends it to the writer thread.
fn frame_record(
    cfg: &Config,
    plan: &Plan,
    frames_dir: &Path,
    k: KeptFrame,
    records: &mut Vec<FrameRecord>,
    to_writer: &crossbeam_channel::Sender<(PathBuf, crate::image::Frame)>,
) -> Result<(), Error> {
    let stop = &plan.stops[k.stop];
    let file = format!("frames/stop{:02}_{:03}.png", k.stop, k.stack_index);
    let path = frames_dir.join(file.trim_start_matches("frames/"));
    records.push(FrameRecord {
        file,
        stop: k.stop,
        stop_label: stop.label(),
        stack_index: k.stack_index,
        requested_exposure_s: stop.exposure.as_secs_f64(),
        exposure_s: k.exposure.as_secs_f64(),
        reported_exposure_s: k.frame.reported.as_ref().map(|r| r.exposure.as_secs_f64()),
        requested_gain: cfg.bracket.gain,
        gain: k.gain,
        nd_od: stop.od,
        nd_transmission: nd_transmission(stop.od),
        seq: k.frame.seq,
        timestamp_s: k.frame.timestamp.as_secs_f64(),
        settle_frames_skipped: k.settle_skipped,
        settle_attempts: k.attempts,
        clipped_fraction: k.stats.clipped,
        dark_fraction: k.stats.dark,
        bit_depth: if k.frame.bit_depth <= 8 { 8 } else { 16 },
    });
    to_writer
        .send((path, k.frame))
        .map_err(|_| Error::bad_input(frames_dir, "the frame writer stopped (its error follows)"))
}

/// The HDR outputs of a capture: `response.csv` + `response.png` (recovered
/// from the bracket), `radiance.exr` (f32, with variance, valid and flag
/// channels), and for the simulator `truth.exr` + `truth.json` (its per-pixel
/// scene radiance, sensor profile and frames: [`truth`]).
fn write_hdr(
    dir: &Path,
    manifest: &mut Manifest,
    truth: Option<&SimTruth>,
    compression: crate::io::exr::ExrCompression,
) -> Result<Option<crate::image::RadianceMap>, Error> {
    use crate::hdr::pipeline::stack_to_radiance;
    use crate::hdr::stack::ExposureStack;
    let stack = ExposureStack::from_manifest(manifest, dir);
    let distinct = {
        let mut t: Vec<f64> = stack.frames.iter().map(|f| f.effective_s()).collect();
        t.sort_by(f64::total_cmp);
        t.dedup_by(|a, b| (*a / *b - 1.0).abs() < 1e-6);
        t.len()
    };
    if distinct < 2 {
        manifest
            .warnings
            .push("fewer than two distinct exposures: no radiance map (merge with a known --response)".into());
        return Ok(None);
    }
    // The camera profile's noise model where it has one; else measured from
    // the capture's repeated stops, else the default sensor's.
    let profile: crate::config::CameraProfile = serde_json::from_value(manifest.profile.clone()).unwrap_or_default();
    let (recover, merge) = crate::hdr::pipeline::options_with_noise(profile.full_well_e.zip(profile.read_noise_e));
    let made = stack_to_radiance(&stack, None, &recover, &merge)?;
    manifest.hdr = Some(made.record());
    manifest.warnings.extend(made.warnings.iter().cloned());
    let (map, response, report) = (made.map, made.response, made.report);
    response.write_csv(&dir.join("response.csv"))?;
    crate::hdr::response::plot(&response, &dir.join("response.png"))?;
    use crate::io::exr::{write_radiance_exr_with, Precision};
    write_radiance_exr_with(&dir.join("radiance.exr"), &map, Precision::F32, compression)?;
    if let Some(r) = report {
        manifest.warnings.extend(r.warnings.iter().cloned());
        manifest.warnings.extend(
            r.monotone_fixes
                .iter()
                .enumerate()
                .filter(|(_, n)| **n > 0)
                .map(|(c, n)| format!("response channel {c}: {n} codes adjusted to keep the curve monotone")),
        );
    }
    if let Some(t) = truth {
        truth::write_truth(dir, manifest, t)?;
    }
    Ok(Some(map))
}

#[cfg(test)]
mod aim_tests;
#[cfg(test)]
mod tests;
