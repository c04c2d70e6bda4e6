//! `lightprobe calibrate`, `lightprobe stereo` and `lightprobe track`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use lightprobe::calib::detect::Detector;
use lightprobe::calib::job::{apply_detector, collect_live, detect_images, resolve_detector, run, view_of, Input};
use lightprobe::calib::stereo::stereo_calibrate;
use lightprobe::calib::{Board, CalibOptions, LensModel};

/// Arguments of `lightprobe calibrate`.
#[derive(Args)]
pub struct CalibrateCmd {
    /// Image files, a glob (quote it): `'views/*.png'`.
    #[arg(long, required_unless_present = "live")]
    images: Option<String>,
    /// Board: `chessboard:COLSxROWS:SQUARE_M` (inner corners) or
    /// `charuco:SQUARESXxSQUARESY:SQUARE_M:MARKER_M[:DICT]`.
    #[arg(long)]
    board: String,
    /// Output `camera.yml`; the profile, corners.vnl and plots go beside it.
    #[arg(long)]
    out: PathBuf,
    /// Lens model: auto (cross-validated), pinhole2, pinhole5, rational8, fisheye4.
    #[arg(long, default_value = "auto", value_parser = parse_model)]
    model: ModelChoice,
    /// Hold fx = fy (OpenCV's CALIB_FIX_ASPECT_RATIO).
    #[arg(long)]
    fix_aspect: bool,
    /// Chessboard detector: auto (both; the one with the lower held-out error), sb, classic.
    #[arg(long, default_value = "auto")]
    detector: String,
    /// Fix the classic detector's cornerSubPix half-window (default: sized from the squares).
    #[arg(long)]
    subpix_window: Option<u32>,
    /// Keep outlier views in the final fit (they are still flagged).
    #[arg(long)]
    keep_outliers: bool,
    /// Calibrate live from the camera of --config instead of files.
    #[arg(long)]
    live: bool,
    /// Config file for --live (default: the built-in simulated camera).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Distinct views to collect in --live mode.
    #[arg(long, default_value_t = 20)]
    views: usize,
}

/// Expands a glob with `*` and `?` in its last component (sorted).
pub fn expand_glob(pattern: &str) -> Result<Vec<PathBuf>> {
    let p = Path::new(pattern);
    let (dir, pat) = match (p.parent(), p.file_name()) {
        (Some(d), Some(f)) => (d.to_path_buf(), f.to_string_lossy().into_owned()),
        _ => bail!("--images {pattern:?} is not a file pattern"),
    };
    if !pat.contains(['*', '?']) {
        return Ok(if p.exists() { vec![p.to_path_buf()] } else { vec![] });
    }
    let read_dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir.as_path()
    };
    let mut out: Vec<PathBuf> = std::fs::read_dir(read_dir)
        .with_context(|| format!("cannot list {} for --images", read_dir.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| wildcard(&pat, &e.file_name().to_string_lossy()))
        .map(|e| dir.join(e.file_name()))
        .collect();
    out.sort();
    Ok(out)
}

fn wildcard(pat: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pat.chars().collect(), name.chars().collect());
    // Dynamic programming over (pattern prefix, name prefix).
    let mut m = vec![vec![false; n.len() + 1]; p.len() + 1];
    m[0][0] = true;
    for i in 1..=p.len() {
        m[i][0] = m[i - 1][0] && p[i - 1] == '*';
        for j in 1..=n.len() {
            m[i][j] = match p[i - 1] {
                '*' => m[i - 1][j] || m[i][j - 1],
                '?' => m[i - 1][j - 1],
                c => m[i - 1][j - 1] && c == n[j - 1],
            };
        }
    }
    m[p.len()][n.len()]
}

/// `--model`: a lens model, or `auto` (chosen by cross-validation).
#[derive(Clone, Copy, Debug)]
pub struct ModelChoice(Option<LensModel>);

fn parse_model(s: &str) -> std::result::Result<ModelChoice, String> {
    if s == "auto" {
        return Ok(ModelChoice(None));
    }
    LensModel::parse(s)
        .map(|m| ModelChoice(Some(m)))
        .map_err(|e| e.to_string())
}

fn options(model: ModelChoice, fix_aspect: bool, keep_outliers: bool) -> Result<CalibOptions> {
    Ok(CalibOptions {
        lens: model.0,
        fix_aspect,
        reject_outliers: !keep_outliers,
    })
}

/// The live frames of `--config`'s camera ([`lightprobe::capture::calibrate::live_board_source`]).
fn live_source(
    config: Option<&Path>,
    board: &Board,
) -> Result<Box<dyn FnMut() -> lightprobe::error::Result<lightprobe::image::Gray8>>> {
    let cfg = crate::load_config(config)?;
    Ok(lightprobe::capture::calibrate::live_board_source(&cfg, board)?)
}

/// Runs `lightprobe calibrate`.
pub fn calibrate(cmd: CalibrateCmd) -> Result<()> {
    let board = Board::parse(&cmd.board)?;
    let detector = Detector::parse(&cmd.detector)?;
    let opts = options(cmd.model, cmd.fix_aspect, cmd.keep_outliers)?;
    let (inputs, size, source): (Vec<Input>, (u32, u32), String) = if cmd.live {
        let mut next = live_source(cmd.config.as_deref(), &board)?;
        let bar = crate::progress_bar();
        bar.set_length(cmd.views as u64);
        let (inputs, size) = collect_live(
            &mut *next,
            &board,
            detector,
            cmd.views,
            cmd.views * 30,
            &mut |n, _, _| bar.set_position(n as u64),
        )?;
        bar.finish_and_clear();
        (inputs, size, "live".into())
    } else {
        let pattern = cmd.images.clone().unwrap_or_default();
        let paths = expand_glob(&pattern)?;
        let (inputs, size) = detect_images(&paths, &board, detector, cmd.subpix_window)?;
        (inputs, size, pattern)
    };
    let r = run(&inputs, size, &board, &opts, &cmd.out, &source)?;
    let c = &r.calibration;
    println!(
        "{} of {} images had the board; lens {}; fx {:.3} fy {:.3} cx {:.3} cy {:.3}; RMS {:.3} px",
        r.images.1,
        r.images.0,
        c.lens.name(),
        c.model.fx,
        c.model.fy,
        c.model.cx,
        c.model.cy,
        c.rms
    );
    let names = &c.covariance.names;
    let sd: Vec<String> = names
        .iter()
        .enumerate()
        .map(|(i, n)| format!("{n} {:.3e}", c.covariance.stdev(i)))
        .collect();
    println!("1σ: {}", sd.join(", "));
    println!(
        "projection 1σ: max {:.3} px, rms {:.3} px; corner noise σ̂ {:.3} px (dof {})",
        r.projection_sigma.0, r.projection_sigma.1, c.covariance.sigma_px, c.covariance.dof
    );
    if let Some(d) = &c.detector {
        println!("{d}");
    }
    if let Some(s) = &c.selection {
        for cand in &s.candidates {
            println!(
                "model {:9} train {:.3} px, held out {:.3} px{}",
                cand.lens.name(),
                cand.train_rms,
                cand.test_rms,
                if cand.lens == s.chosen { "  <- chosen" } else { "" }
            );
        }
    }
    for (name, rms, flagged) in c.screening.iter().filter(|s| s.2) {
        println!(
            "outlier view {name}: {rms:.3} px{}",
            if *flagged && cmd.keep_outliers {
                " (kept)"
            } else {
                " (dropped)"
            }
        );
    }
    for w in &c.warnings {
        println!("warning: {w}");
    }
    for p in &r.written {
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// Arguments of `lightprobe stereo`.
#[derive(Args)]
pub struct StereoCmd {
    /// Left-eye images (glob); paired with the right-eye images by sorted order.
    #[arg(long)]
    left: String,
    /// Right-eye images (glob).
    #[arg(long)]
    right: String,
    /// Board spec, as for calibrate.
    #[arg(long)]
    board: String,
    /// Output folder: left/camera.yml, right/camera.yml, stereo.yml.
    #[arg(long)]
    out: PathBuf,
    /// Lens model for both eyes: auto, pinhole2, pinhole5, rational8, fisheye4.
    #[arg(long, default_value = "auto", value_parser = parse_model)]
    model: ModelChoice,
}

/// Runs `lightprobe stereo`.
pub fn stereo(cmd: StereoCmd) -> Result<()> {
    let board = Board::parse(&cmd.board)?;
    let (l, r) = (expand_glob(&cmd.left)?, expand_glob(&cmd.right)?);
    if l.len() != r.len() {
        bail!(
            "{} left images but {} right images; pair them one to one",
            l.len(),
            r.len()
        );
    }
    let opts = options(cmd.model, false, false)?;
    let (mut li, ls) = detect_images(&l, &board, Detector::Auto, None)?;
    let (mut ri, rs) = detect_images(&r, &board, Detector::Auto, None)?;
    // One detector for both eyes (the left eye's choice), so that a pair's
    // corners come from the same detector.
    if let Some(choice) = resolve_detector(&mut li, &board, ls, &opts) {
        println!("left eye: {choice}; the right eye uses the same detector");
        apply_detector(&mut ri, &choice.chosen);
    }
    let left = run(&li, ls, &board, &opts, &cmd.out.join("left/camera.yml"), &cmd.left)?;
    let right = run(&ri, rs, &board, &opts, &cmd.out.join("right/camera.yml"), &cmd.right)?;
    let mut pairs = Vec::new();
    let mut poses = Vec::new();
    for (a, b) in li.iter().zip(&ri) {
        if let (Some(da), Some(db)) = (&a.detection, &b.detection) {
            if da.ids == db.ids {
                if let Some(k) = left.calibration.views.iter().position(|v| v.name == a.name) {
                    pairs.push((view_of(&board, &a.name, da), view_of(&board, &b.name, db)));
                    poses.push(left.calibration.poses[k]);
                }
            }
        }
    }
    let s = stereo_calibrate(&left.calibration.model, &right.calibration.model, &pairs, &poses)?;
    let y = lightprobe::calib::output::stereo_yml(&s.right_from_left, s.rms, pairs.len());
    let path = cmd.out.join("stereo.yml");
    lightprobe::io::atomic::write_atomic(&path, y.as_bytes())?;
    println!(
        "{} pairs; baseline {:.2} mm; RMS {:.3} px (check {:.3}); wrote {}",
        pairs.len(),
        s.baseline_m * 1e3,
        s.rms,
        s.rms_check,
        path.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::wildcard;

    #[test]
    fn wildcards_match_like_a_shell() {
        assert!(wildcard("left*.jpg", "left01.jpg"));
        assert!(wildcard("view-??.png", "view-07.png"));
        assert!(!wildcard("left*.jpg", "right01.jpg"));
        assert!(!wildcard("*.png", "a.png.bak"));
    }
}
