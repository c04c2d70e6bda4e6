//! The calibration job behind `lightprobe calibrate`: images (or live
//! frames) in, every output file out.
//!
//! Outputs, beside `camera.yml` (all written atomically):
//! - `camera.yml`: OpenCV FileStorage ([`super::output`]);
//! - `camera.toml`: the profile with the uncertainty;
//! - `corners.vnl`: the detected corners, for mrcal;
//! - `coverage.png`, `uncertainty.png`, `residuals.png`.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::board::Board;
use super::choose::{choose, DetectorChoice};
use super::detect::{detect_both, detect_with_window, load_gray, Detection, Detector};
use super::output::{corners_vnl, write_camera_yml, Profile};
use super::plots::{coverage_png, heatmap_png, residuals_png};
use super::uncertainty::{uncertainty_map, view_residuals, ViewObs};
use super::{calibrate, CalibOptions, Calibration};
use crate::api::Coverage;
use crate::error::Error;
use crate::image::Gray8;
use crate::io::atomic::write_atomic;

/// One input image and what was found in it.
#[derive(Clone, Debug)]
pub struct Input {
    /// The name used in the outputs (the path as given).
    pub name: String,
    /// The detection, if the board was found.
    pub detection: Option<Detection>,
    /// Under `--detector auto`, the other detector's detection of the same
    /// image, for [`resolve_detector`]; `None` once resolved.
    pub alternative: Option<Detection>,
}

impl Input {
    /// An image's detections by `detector`: under [`Detector::Auto`] both
    /// chessboard detectors run, SB's detection first where it found the board.
    fn detect(
        name: String,
        img: &Gray8,
        board: &Board,
        detector: Detector,
        half_window: Option<u32>,
    ) -> Result<Input, Error> {
        let (detection, alternative) = if detector == Detector::Auto {
            match detect_both(img, board, half_window)? {
                (Some(a), b) => (Some(a), b),
                (None, b) => (b, None),
            }
        } else {
            (detect_with_window(img, board, detector, half_window)?, None)
        };
        Ok(Input {
            name,
            detection,
            alternative,
        })
    }
}

/// `--detector auto` over a set: scores both detectors' corners on the
/// images where both found the board by held-out error
/// ([`super::choose`]) and gives every image the winner's corners (the
/// other detector's where the winner missed it). `None` when no image has
/// two detections (a fixed detector, or ChArUco).
pub fn resolve_detector(
    inputs: &mut [Input],
    board: &Board,
    size: (u32, u32),
    opts: &CalibOptions,
) -> Option<DetectorChoice> {
    if inputs.iter().all(|i| i.alternative.is_none()) {
        return None;
    }
    let by = |method: &str| -> Vec<Option<ViewObs>> {
        inputs
            .iter()
            .map(|i| {
                [&i.detection, &i.alternative]
                    .into_iter()
                    .flatten()
                    .find(|d| d.method == method)
                    .map(|d| view_of(board, &i.name, d))
            })
            .collect()
    };
    let lens = opts.lens.unwrap_or(super::LensModel::Pinhole5);
    let choice = choose(&by("sb"), &by("classic"), size.0, size.1, lens, opts.fix_aspect);
    apply_detector(inputs, &choice.chosen);
    tracing::info!("--detector auto: {choice}");
    Some(choice)
}

/// Gives every image `method`'s detection (`sb` or `classic`) where it has
/// one, the other's otherwise, and drops the alternatives.
pub fn apply_detector(inputs: &mut [Input], method: &str) {
    for i in inputs.iter_mut() {
        let alt = i.alternative.take();
        let keep = i.detection.as_ref().is_some_and(|d| d.method == method);
        if !keep && alt.is_some() {
            i.detection = alt;
        }
    }
}

/// The observations of one detection.
pub fn view_of(board: &Board, name: &str, d: &Detection) -> ViewObs {
    let obj = board.object_points();
    ViewObs {
        name: name.to_string(),
        object: d.ids.iter().map(|&i| obj[i]).collect(),
        image: d.corners.clone(),
    }
}

/// Detects the board in every image, in parallel (`half_window`: see
/// [`detect_with_window`]). Unreadable images are errors; images without a
/// board are kept as `detection: None`.
pub fn detect_images(
    paths: &[PathBuf],
    board: &Board,
    detector: Detector,
    half_window: Option<u32>,
) -> Result<(Vec<Input>, (u32, u32)), Error> {
    if paths.is_empty() {
        return Err(Error::bad_input(
            "--images",
            "the glob matched no files; check the pattern and quote it",
        ));
    }
    type Found = Result<(Input, (u32, u32)), Error>;
    let found: Vec<Found> = paths
        .par_iter()
        .map(|p| {
            let img = load_gray(p)?;
            let input = Input::detect(p.to_string_lossy().into_owned(), &img, board, detector, half_window)?;
            Ok((input, (img.width, img.height)))
        })
        .collect();
    let mut inputs = Vec::new();
    let mut size = None;
    for r in found {
        let (inp, s) = r?;
        if *size.get_or_insert(s) != s {
            return Err(Error::bad_input(
                &inp.name,
                format!(
                    "is {}x{} but the first image is {}x{}; calibrate one camera at one resolution",
                    s.0,
                    s.1,
                    size.unwrap().0,
                    size.unwrap().1
                ),
            ));
        }
        inputs.push(inp);
    }
    Ok((inputs, size.unwrap_or((0, 0))))
}

/// Detects frames one at a time until `want` distinct views are found, for
/// the live mode. A view is distinct when its board centre lies more than
/// 8% of the image diagonal from every kept view's, or its apparent size
/// differs by more than 20%: a hand-held board sweeping the image. Each
/// kept view is reported with the count so far and the corners' coverage
/// of the image ([`Coverage`]: where the next view is needed).
pub fn collect_live(
    next: &mut dyn FnMut() -> Result<Gray8, Error>,
    board: &Board,
    detector: Detector,
    want: usize,
    max_frames: usize,
    on_view: &mut dyn FnMut(usize, usize, &Coverage),
) -> Result<(Vec<Input>, (u32, u32)), Error> {
    let mut corners: Vec<[f64; 2]> = Vec::new();
    let mut kept: Vec<(glam::DVec2, f64)> = Vec::new();
    let mut inputs = Vec::new();
    let mut size = (0, 0);
    for frame in 0..max_frames {
        if inputs.len() >= want {
            break;
        }
        let img = next()?;
        size = (img.width, img.height);
        let input = Input::detect(format!("live-{frame:05}"), &img, board, detector, None)?;
        let Some(d) = &input.detection else {
            continue;
        };
        let n = d.corners.len() as f64;
        let c = d.corners.iter().copied().sum::<glam::DVec2>() / n;
        let spread = (d.corners.iter().map(|q| (*q - c).length_squared()).sum::<f64>() / n).sqrt();
        let diag = (size.0 as f64).hypot(size.1 as f64);
        let distinct = kept
            .iter()
            .all(|(kc, ks)| (c - *kc).length() > 0.08 * diag || (spread / ks - 1.0).abs() > 0.2);
        if distinct {
            kept.push((c, spread));
            corners.extend(d.corners.iter().map(|q| [q.x, q.y]));
            inputs.push(input);
            on_view(
                inputs.len(),
                want,
                &Coverage::of(corners.iter().copied(), size.0, size.1),
            );
        }
    }
    if inputs.len() < want {
        tracing::warn!(
            "live: only {} distinct views in {max_frames} frames (wanted {want})",
            inputs.len()
        );
    }
    Ok((inputs, size))
}

/// What a finished job reports.
#[derive(Debug)]
pub struct Report {
    /// The calibration.
    pub calibration: Calibration,
    /// Images in, and with a board found.
    pub images: (usize, usize),
    /// Largest and RMS projection 1σ over the image (px).
    pub projection_sigma: (f64, f64),
    /// Files written.
    pub written: Vec<PathBuf>,
    /// The inputs as calibrated: under `--detector auto`, each image's
    /// detection by the chosen detector.
    pub inputs: Vec<Input>,
}

/// Calibrates from detections and writes every output next to `out_yml`.
pub fn run(
    inputs: &[Input],
    size: (u32, u32),
    board: &Board,
    opts: &CalibOptions,
    out_yml: &Path,
    source: &str,
) -> Result<Report, Error> {
    let mut inputs = inputs.to_vec();
    let choice = resolve_detector(&mut inputs, board, size, opts);
    let inputs = &inputs[..];
    // Every detected board, outliers included: calibration screens them, and
    // mrcal (corners.vnl) rejects its own.
    let all_views: Vec<Option<ViewObs>> = inputs
        .iter()
        .map(|i| i.detection.as_ref().map(|d| view_of(board, &i.name, d)))
        .collect();
    let views: Vec<ViewObs> = all_views.iter().flatten().cloned().collect();
    let found = views.len();
    let mut c = calibrate(views, size.0, size.1, opts)?;
    c.detector = choice;
    let grid = uncertainty_map(&c.model, &c.covariance, 33, 25);
    let proj = (grid.max(), grid.rms());
    let dir = out_yml
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create output folder", dir, e))?;
    let mut written = Vec::new();
    let mut put = |name: &str, bytes: &[u8]| -> Result<(), Error> {
        let p = dir.join(name);
        write_atomic(&p, bytes)?;
        written.push(p);
        Ok(())
    };
    let ids: Vec<Option<Vec<usize>>> = inputs
        .iter()
        .map(|i| i.detection.as_ref().map(|d| d.ids.clone()))
        .collect();
    let by_view_all: Vec<(String, Option<&ViewObs>)> = inputs
        .iter()
        .zip(&all_views)
        .map(|(i, v)| (i.name.clone(), v.as_ref()))
        .collect();
    put(
        "corners.vnl",
        corners_vnl(&by_view_all, board.object_points().len(), &ids).as_bytes(),
    )?;
    put("camera.toml", Profile::new(source, &c, proj).to_toml()?.as_bytes())?;
    put("coverage.png", &coverage_png(&c.views, size.0, size.1)?)?;
    put(
        "uncertainty.png",
        &heatmap_png(&grid, size.0, size.1, "Projection uncertainty, 1σ worst direction (px)")?,
    )?;
    let res: Vec<Vec<glam::DVec2>> = c
        .views
        .iter()
        .zip(&c.poses)
        .map(|(v, p)| view_residuals(&c.model, p, v))
        .collect();
    put("residuals.png", &residuals_png(&res, c.covariance.sigma_px)?)?;
    write_camera_yml(out_yml, &c)?;
    written.push(out_yml.to_path_buf());
    Ok(Report {
        calibration: c,
        images: (inputs.len(), found),
        projection_sigma: proj,
        written,
        inputs: inputs.to_vec(),
    })
}
