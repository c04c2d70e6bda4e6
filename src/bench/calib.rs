//! `lightprobe bench calib`: the calibration trade on the simulator (the
//! HMD camera of [`crate::bench::calibset`], 1280 × 960, board
//! [`SIM_BOARD`]), measured against its truth:
//! - detector (SB, classic, and auto's choice between them by held-out
//!   error, [`crate::calib::choose`]) against corner error, views found and
//!   time;
//! - number of views against parameter error, predicted σ and solve time;
//! - the projection error after the implied rotation (RMS over the image).
//!
//! and the same three detectors on the real left-camera set
//! (`tests/data/valid/calib/opencv-left`, 13 views of a 9 × 6 board; another
//! folder through `LIGHTPROBE_CALIB_REAL`): time, held-out error and fx,
//! beside the classic detector at OpenCV's sample setting (`cornerSubPix`
//! `winSize` (5,5)), which the integration test checks against OpenCV's own
//! calibration.
//!
//! It also writes the first 20 rendered views and `truth.json` for
//! `tools/bench-calib`, which runs OpenCV Python and mrcal on them.

use std::path::Path;
use std::time::Instant;

use glam::DVec2;
use rayon::prelude::*;

use crate::bench::calibset::{hmd_camera, SimViews, SIM_BOARD};
use crate::calib::choose::{choose, folds_for, held_out};
use crate::calib::detect::{detect, Detector};
use crate::calib::job::{detect_images, resolve_detector, view_of};
use crate::calib::output::distortion_parts;
use crate::calib::uncertainty::{projection_difference_aligned, ViewObs};
use crate::calib::{calibrate, Board, CalibOptions, LensModel};
use crate::camera::sim::views::RenderSettings;
use crate::error::Error;
use crate::io::atomic::write_atomic;
use crate::plot::{palette, Plot, Scale, Series};

/// One detector's row.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DetectorRow {
    /// `sb`, `classic` or `auto (chose …)`.
    pub detector: String,
    /// Views where the board was found, of all rendered.
    pub found: (usize, usize),
    /// Median and p95 corner error against the exact projection (px).
    pub corner_error: (f64, f64),
    /// Mean detection time per image (ms).
    pub ms_per_image: f64,
    /// fx error (%) of a pinhole5 fit on the first 20 found views.
    pub fx_error_pct: f64,
    /// RMS projection error over the image after the implied rotation (px).
    pub projection_rms_px: f64,
}

/// One detector's row on the real set.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RealRow {
    /// `sb`, `classic`, `auto` or `classic (5,5)`.
    pub detector: String,
    /// What auto chose.
    pub chose: Option<String>,
    /// Views where the board was found, of all images.
    pub found: (usize, usize),
    /// Detection time per image, 1 core (ms); auto's includes its choice.
    pub ms_per_image: f64,
    /// Held-out RMS, K-fold over its views, pinhole5 (px).
    pub held_out_rms_px: f64,
    /// RMS of the pinhole5 fit to all its views (px).
    pub rms_px: f64,
    /// fx of that fit.
    pub fx: f64,
}

/// One view count's row.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ViewsRow {
    /// Views used.
    pub views: usize,
    /// |fx − truth|/truth and |cx − truth|/truth (%).
    pub fx_cx_error_pct: (f64, f64),
    /// Predicted 1σ of fx (%).
    pub fx_sigma_pct: f64,
    /// RMS projection error over the image after the implied rotation (px).
    pub projection_rms_px: f64,
    /// Calibration time (ms): solve, screening and covariance.
    pub ms: f64,
}

/// The measured trade.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CalibBench {
    /// Per detector.
    pub detectors: Vec<DetectorRow>,
    /// Per view count.
    pub views: Vec<ViewsRow>,
    /// Per detector on the real set (empty when it is not found).
    pub real: Vec<RealRow>,
}

fn real_set_dir() -> Option<std::path::PathBuf> {
    let default = "tests/data/valid/calib/opencv-left";
    [
        std::env::var_os("LIGHTPROBE_CALIB_REAL").map(Into::into),
        Some(default.into()),
        Some(Path::new(env!("CARGO_MANIFEST_DIR")).join(default)),
    ]
    .into_iter()
    .flatten()
    .find(|p: &std::path::PathBuf| p.is_dir())
}

/// The three detectors on the real set (see the module docs).
fn real_rows() -> Result<Vec<RealRow>, Error> {
    let Some(dir) = real_set_dir() else {
        tracing::warn!("bench calib: the real set (tests/data/valid/calib/opencv-left) is not here; skipped");
        return Ok(Vec::new());
    };
    let mut paths: Vec<std::path::PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| Error::io("cannot list", &dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jpg" || x == "png"))
        .collect();
    paths.sort();
    let board = Board::parse("chessboard:9x6:0.025")?;
    let opts = CalibOptions {
        lens: Some(LensModel::Pinhole5),
        ..CalibOptions::default()
    };
    let mut rows = Vec::new();
    for (name, det, window) in [
        ("sb", Detector::Sb, None),
        ("classic", Detector::Classic, None),
        ("auto", Detector::Auto, None),
        ("classic (5,5)", Detector::Classic, Some(5)),
    ] {
        let t0 = Instant::now();
        let (mut inputs, size) = detect_images(&paths, &board, det, window)?;
        let detect_ms = t0.elapsed().as_secs_f64() * 1e3 * rayon::current_num_threads() as f64;
        let t1 = Instant::now();
        let choice = resolve_detector(&mut inputs, &board, size, &opts);
        let ms = (detect_ms + t1.elapsed().as_secs_f64() * 1e3) / paths.len() as f64;
        let views: Vec<ViewObs> = inputs
            .iter()
            .filter_map(|i| i.detection.as_ref().map(|d| view_of(&board, &i.name, d)))
            .collect();
        let (h, rms, fx) = held_out(
            &views,
            size.0,
            size.1,
            LensModel::Pinhole5,
            false,
            folds_for(views.len()),
        )?;
        rows.push(RealRow {
            detector: name.into(),
            chose: choice.map(|c| c.chosen),
            found: (views.len(), paths.len()),
            ms_per_image: ms,
            held_out_rms_px: h,
            rms_px: rms,
            fx,
        });
    }
    Ok(rows)
}

fn nearest_error(found: &[DVec2], exact: &[DVec2]) -> Vec<f64> {
    found
        .iter()
        .map(|q| exact.iter().map(|t| (*t - *q).length()).fold(f64::INFINITY, f64::min))
        .collect()
}

fn pct(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs() * 100.0
}

/// Runs the benchmark; writes plots, 20 views and `truth.json` under `out`.
pub fn run(out: &Path) -> Result<CalibBench, Error> {
    let truth = hmd_camera();
    let board = Board::parse(SIM_BOARD)?;
    let set = SimViews::render(&truth, &board, None, 40, &RenderSettings::default(), 77);
    let exact = set.truth_views();
    let pinhole5 = CalibOptions {
        lens: Some(LensModel::Pinhole5),
        ..CalibOptions::default()
    };
    let mut detectors = Vec::new();
    let mut sb_views: Vec<ViewObs> = Vec::new();
    let mut by_detector: Vec<(Vec<Option<ViewObs>>, f64)> = Vec::new();
    for (name, det) in [
        ("sb", Detector::Sb),
        ("classic", Detector::Classic),
        ("auto", Detector::Auto),
    ] {
        let t0 = Instant::now();
        let mut label = name.to_string();
        let (found, ms): (Vec<Option<ViewObs>>, f64) = if det == Detector::Auto {
            // Both detections are at hand: auto costs both plus its choice.
            let c = choose(
                &by_detector[0].0,
                &by_detector[1].0,
                truth.width,
                truth.height,
                LensModel::Pinhole5,
                false,
            );
            let ms = by_detector[0].1 + by_detector[1].1 + t0.elapsed().as_secs_f64() * 1e3 / set.images.len() as f64;
            let (first, other) = if c.chosen == "sb" { (0, 1) } else { (1, 0) };
            let found = (0..set.images.len())
                .map(|i| {
                    by_detector[first].0[i]
                        .clone()
                        .or_else(|| by_detector[other].0[i].clone())
                })
                .collect();
            tracing::info!("bench calib, simulated: {c}");
            label = format!("auto (chose {})", c.chosen);
            (found, ms)
        } else {
            let found: Vec<Option<ViewObs>> = set
                .images
                .par_iter()
                .enumerate()
                .map(|(i, img)| Ok(detect(img, &board, det)?.map(|d| view_of(&board, &format!("view-{i:02}"), &d))))
                .collect::<Result<_, Error>>()?;
            let ms = t0.elapsed().as_secs_f64() * 1e3 / set.images.len() as f64 * rayon::current_num_threads() as f64;
            by_detector.push((found.clone(), ms));
            (found, ms)
        };
        let mut err: Vec<f64> = found
            .iter()
            .zip(&exact)
            .filter_map(|(f, e)| f.as_ref().map(|f| nearest_error(&f.image, &e.image)))
            .flatten()
            .collect();
        err.sort_by(f64::total_cmp);
        let views: Vec<ViewObs> = found.into_iter().flatten().collect();
        let n = views.len();
        let c = calibrate(
            views.iter().take(20).cloned().collect(),
            truth.width,
            truth.height,
            &pinhole5,
        )?;
        detectors.push(DetectorRow {
            detector: label,
            found: (n, set.images.len()),
            corner_error: (err[err.len() / 2], err[err.len() * 95 / 100]),
            ms_per_image: ms,
            fx_error_pct: pct(c.model.fx, truth.fx),
            projection_rms_px: projection_difference_aligned(&c.model, &truth, 33, 25).rms(),
        });
        if det == Detector::Sb {
            sb_views = views;
        }
    }
    let mut rows = Vec::new();
    for n in [5, 8, 10, 15, 20, 30, 40] {
        if n > sb_views.len() {
            break;
        }
        let t0 = Instant::now();
        let c = calibrate(sb_views[..n].to_vec(), truth.width, truth.height, &pinhole5)?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        rows.push(ViewsRow {
            views: n,
            fx_cx_error_pct: (pct(c.model.fx, truth.fx), pct(c.model.cx, truth.cx)),
            fx_sigma_pct: c.covariance.stdev(0) / c.model.fx * 100.0,
            projection_rms_px: projection_difference_aligned(&c.model, &truth, 33, 25).rms(),
            ms,
        });
    }
    std::fs::create_dir_all(out.join("views")).map_err(|e| Error::io("cannot create", out, e))?;
    for (i, img) in set.images.iter().take(20).enumerate() {
        write_atomic(&out.join(format!("views/view-{i:02}.png")), &img.to_png()?)?;
    }
    let (_, k) = distortion_parts(&truth.distortion);
    let tj = serde_json::json!({
        "fx": truth.fx, "fy": truth.fy, "cx": truth.cx, "cy": truth.cy,
        "width": truth.width, "height": truth.height, "board": SIM_BOARD, "distortion": k,
    });
    write_atomic(&out.join("truth.json"), tj.to_string().as_bytes())?;
    let plot = Plot {
        title: "Calibration: views against error (simulated HMD camera, SB corners)".into(),
        x_label: "views".into(),
        y_label: "error".into(),
        y_scale: Scale::Log10,
        series: vec![
            Series::new(
                "|fx error| %",
                rows.iter().map(|r| (r.views as f64, r.fx_cx_error_pct.0)).collect(),
                palette(0),
            ),
            Series::new(
                "predicted σ fx %",
                rows.iter().map(|r| (r.views as f64, r.fx_sigma_pct)).collect(),
                palette(1),
            ),
            Series::new(
                "projection RMS px",
                rows.iter().map(|r| (r.views as f64, r.projection_rms_px)).collect(),
                palette(2),
            ),
        ],
        ..Plot::default()
    };
    plot.write_png(&out.join("calib_views.png"))?;
    let real = real_rows()?;
    Ok(CalibBench {
        detectors,
        views: rows,
        real,
    })
}

/// The tables as Markdown.
pub fn table(b: &CalibBench) -> String {
    let mut s = String::from(
        "detector | found | corner error median / p95 (px) | ms per image (1 core) | fx error (20 views) | projection RMS\n---|---|---|---|---|---\n",
    );
    for r in &b.detectors {
        s += &format!(
            "{} | {}/{} | {:.3} / {:.3} | {:.0} | {:.3}% | {:.3} px\n",
            r.detector,
            r.found.0,
            r.found.1,
            r.corner_error.0,
            r.corner_error.1,
            r.ms_per_image,
            r.fx_error_pct,
            r.projection_rms_px
        );
    }
    if !b.real.is_empty() {
        s +=
            "\nreal left-camera set, pinhole5 | found | ms per image (1 core) | held-out RMS | RMS | fx\n---|---|---|---|---|---\n";
        for r in &b.real {
            let name = match &r.chose {
                Some(c) => format!("{} (chose {c})", r.detector),
                None => r.detector.clone(),
            };
            s += &format!(
                "{name} | {}/{} | {:.0} | {:.3} px | {:.3} px | {:.2}\n",
                r.found.0, r.found.1, r.ms_per_image, r.held_out_rms_px, r.rms_px, r.fx
            );
        }
    }
    s += "\nviews | fx error | cx error | predicted σ fx | projection RMS | calibrate ms\n---|---|---|---|---|---\n";
    for r in &b.views {
        s += &format!(
            "{} | {:.3}% | {:.3}% | {:.3}% | {:.3} px | {:.0}\n",
            r.views, r.fx_cx_error_pct.0, r.fx_cx_error_pct.1, r.fx_sigma_pct, r.projection_rms_px, r.ms
        );
    }
    s
}
