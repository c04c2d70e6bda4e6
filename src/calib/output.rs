//! Calibration outputs: OpenCV's `camera.yml`, the TOML profile with the
//! uncertainty, and mrcal's `corners.vnl`.
//!
//! `camera.yml` is written in `cv::FileStorage`'s YAML dialect (`%YAML:1.0`,
//! `!!opencv-matrix` with `rows`, `cols`, `dt: d`, `data`) with the keys of
//! DESIGN.md: `image_width`, `image_height`, `camera_matrix`,
//! `distortion_coefficients` (5 values for pinhole models, 8 for rational,
//! 4 for fisheye), `distortion_model`, `avg_reprojection_error` and
//! `per_view_reprojection_errors`. [`read_camera_yml`] reads those keys back,
//! from our files or OpenCV's.

use std::fmt::Write as _;
use std::path::Path;

use super::uncertainty::ViewObs;
use super::Calibration;
use crate::error::Error;
use crate::geom::{CameraModel, Distortion};
use crate::io::atomic::write_atomic;

/// Appends `key` as a `cv::FileStorage` `!!opencv-matrix` of doubles (row-major `data`).
pub fn matrix(out: &mut String, key: &str, rows: usize, cols: usize, data: &[f64]) {
    let _ = writeln!(
        out,
        "{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d"
    );
    let vals: Vec<String> = data.iter().map(|v| format!("{v:.17e}")).collect();
    let _ = writeln!(out, "   data: [ {} ]", vals.join(", "));
}

/// The distortion model's name and coefficients.
pub fn distortion_parts(d: &Distortion) -> (&'static str, Vec<f64>) {
    match d {
        Distortion::Pinhole5 { k } => ("pinhole5", k.to_vec()),
        Distortion::Rational8 { k } => ("rational8", k.to_vec()),
        Distortion::Fisheye4 { k } => ("fisheye4", k.to_vec()),
    }
}

/// `camera.yml` text for a model with its errors.
pub fn camera_yml(model: &CameraModel, rms: f64, per_view: &[f64]) -> String {
    let mut s = String::from("%YAML:1.0\n---\n");
    let _ = writeln!(s, "image_width: {}\nimage_height: {}", model.width, model.height);
    matrix(
        &mut s,
        "camera_matrix",
        3,
        3,
        &[model.fx, 0.0, model.cx, 0.0, model.fy, model.cy, 0.0, 0.0, 1.0],
    );
    let (name, k) = distortion_parts(&model.distortion);
    matrix(&mut s, "distortion_coefficients", k.len(), 1, &k);
    let _ = writeln!(s, "distortion_model: \"{name}\"");
    let _ = writeln!(s, "avg_reprojection_error: {rms:.17e}");
    if !per_view.is_empty() {
        matrix(&mut s, "per_view_reprojection_errors", per_view.len(), 1, per_view);
    }
    s
}

/// Writes `camera.yml` atomically.
pub fn write_camera_yml(path: &Path, c: &Calibration) -> Result<(), Error> {
    write_atomic(path, camera_yml(&c.model, c.rms, &c.per_view_rms).as_bytes())
}

fn yml_scalar<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines()
        .find_map(|l| l.strip_prefix(key).and_then(|r| r.strip_prefix(':')))
        .map(|v| v.trim().trim_matches('"'))
}

/// The byte offset of the line holding `key:` as a whole key: at the start
/// of a line (after indentation), not as the tail of a longer key, so that
/// `camera_matrix` does not match `new_camera_matrix:`.
fn yml_key_line(text: &str, key: &str) -> Option<usize> {
    let mut offset = 0;
    for line in text.split_inclusive('\n') {
        let body = line.trim_start();
        if body.strip_prefix(key).is_some_and(|r| r.starts_with(':')) {
            return Some(offset + (line.len() - body.len()));
        }
        offset += line.len();
    }
    None
}

fn yml_matrix(text: &str, key: &str, path: &Path) -> Result<Vec<f64>, Error> {
    let start =
        yml_key_line(text, key).ok_or_else(|| Error::bad_input(path, format!("no `{key}` in this camera file")))?;
    let rest = &text[start..];
    let open = rest
        .find("data:")
        .and_then(|d| rest[d..].find('[').map(|b| d + b + 1))
        .ok_or_else(|| Error::bad_input(path, format!("`{key}` has no data list")))?;
    let close = rest[open..]
        .find(']')
        .ok_or_else(|| Error::bad_input(path, format!("`{key}`'s data list is not closed")))?;
    rest[open..open + close]
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .map_err(|_| Error::bad_input(path, format!("`{key}` holds a non-number {:?}", v.trim())))
        })
        .collect()
}

/// Reads a camera model from an OpenCV-style `camera.yml`.
pub fn read_camera_yml(path: &Path) -> Result<CameraModel, Error> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("cannot read camera file", path, e))?;
    let int = |key: &str| -> Result<u32, Error> {
        yml_scalar(&text, key)
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| Error::bad_input(path, format!("`{key}` missing or not an integer")))
    };
    let k = yml_matrix(&text, "camera_matrix", path)?;
    if k.len() != 9 {
        return Err(Error::bad_input(path, "camera_matrix must have 9 values"));
    }
    let d = yml_matrix(&text, "distortion_coefficients", path)?;
    let name = yml_scalar(&text, "distortion_model");
    let pad = |n: usize| -> Vec<f64> { (0..n).map(|i| d.get(i).copied().unwrap_or(0.0)).collect() };
    let distortion = match (name, d.len()) {
        (Some("fisheye4"), 4) => Distortion::Fisheye4 {
            k: [d[0], d[1], d[2], d[3]],
        },
        (Some("rational8"), _) | (None, 8 | 12 | 14) => {
            let v = pad(8);
            Distortion::Rational8 {
                k: std::array::from_fn(|i| v[i]),
            }
        }
        (Some("pinhole5") | None, 4 | 5) => {
            let v = pad(5);
            Distortion::Pinhole5 {
                k: std::array::from_fn(|i| v[i]),
            }
        }
        (n, len) => {
            return Err(Error::bad_input(
                path,
                format!("distortion_model {n:?} with {len} coefficients is not one of pinhole5 (5), rational8 (8), fisheye4 (4)"),
            ))
        }
    };
    let m = CameraModel {
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        distortion,
        width: int("image_width")?,
        height: int("image_height")?,
    };
    if !(m.fx > 0.0 && m.fy > 0.0 && m.cx.is_finite() && m.cy.is_finite() && m.width != 0 && m.height != 0) {
        return Err(Error::bad_input(
            path,
            "the focal lengths and image size must be positive",
        ));
    }
    Ok(m)
}

/// `stereo.yml` as `lightprobe stereo` writes it: OpenCV's `R` (row-major)
/// and `T` of right ← left, with the fit's RMS, baseline and pair count.
pub fn stereo_yml(right_from_left: &crate::geom::Rigid, rms: f64, pairs: usize) -> String {
    let mut y = String::from("%YAML:1.0\n---\n");
    // Row-major R: glam stores columns.
    matrix(&mut y, "R", 3, 3, &right_from_left.rotation.transpose().to_cols_array());
    matrix(&mut y, "T", 3, 1, &right_from_left.translation.to_array());
    y += &format!(
        "rms: {rms:e}\nbaseline_m: {:e}\npairs: {pairs}\n",
        right_from_left.translation.length()
    );
    y
}

/// Reads right ← left from a `stereo.yml` ([`stereo_yml`]); the rotation
/// must be orthonormal.
pub fn read_stereo_yml(path: &Path) -> Result<crate::geom::Rigid, Error> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("cannot read the stereo file", path, e))?;
    let r = yml_matrix(&text, "R", path)?;
    let t = yml_matrix(&text, "T", path)?;
    if r.len() != 9 || t.len() != 3 {
        return Err(Error::bad_input(
            path,
            "R must have 9 values and T 3 (write it with `lightprobe stereo`)",
        ));
    }
    let rotation = glam::DMat3::from_cols_array(&[r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]]);
    let ortho = (rotation.transpose() * rotation - glam::DMat3::IDENTITY).to_cols_array();
    if ortho.iter().any(|v| !(v.abs() < 1e-6)) || !(rotation.determinant() > 0.0) {
        return Err(Error::bad_input(path, "R is not a rotation"));
    }
    Ok(crate::geom::Rigid {
        rotation,
        translation: glam::DVec3::new(t[0], t[1], t[2]),
    })
}

/// mrcal's corners cache (`mrcal-calibrate-cameras --corners-cache`): a
/// `# filename x y level` header, one row per board corner per image in
/// the board's order (level 0 = full weight), `filename - - -` for an image
/// whose board was not found, and level `-` (ignored by mrcal) for the
/// corners a partial (ChArUco) detection missed, since mrcal needs every
/// found board to have all its rows.
pub fn corners_vnl(views: &[(String, Option<&ViewObs>)], board_points: usize, ids: &[Option<Vec<usize>>]) -> String {
    let mut s = String::from("# filename x y level\n");
    for ((name, v), ids) in views.iter().zip(ids) {
        match v {
            None => {
                let _ = writeln!(s, "{name} - - -");
            }
            Some(v) => {
                let mut at = vec![None; board_points];
                for (k, q) in v.image.iter().enumerate() {
                    let id = ids.as_ref().map_or(k, |ids| ids[k]);
                    if id < board_points {
                        at[id] = Some(*q);
                    }
                }
                for q in at {
                    match q {
                        Some(q) => {
                            let _ = writeln!(s, "{name} {:.6} {:.6} 0", q.x, q.y);
                        }
                        None => {
                            let _ = writeln!(s, "{name} 0 0 -");
                        }
                    }
                }
            }
        }
    }
    s
}

/// The TOML profile: the model, its uncertainty, the data's quality.
#[derive(Debug, serde::Serialize)]
pub struct Profile {
    /// Camera id or where the images came from.
    pub source: String,
    /// Lens model fitted (`pinhole2` is stored as pinhole5 coefficients).
    pub lens_model: String,
    /// OpenCV distortion model of the coefficients.
    pub distortion_model: String,
    /// Intrinsics.
    pub fx: f64,
    /// Intrinsics.
    pub fy: f64,
    /// Intrinsics.
    pub cx: f64,
    /// Intrinsics.
    pub cy: f64,
    /// Distortion coefficients, OpenCV order.
    pub distortion: Vec<f64>,
    /// Image size.
    pub image_width: u32,
    /// Image size.
    pub image_height: u32,
    /// Whether fx = fy was imposed.
    pub fix_aspect: bool,
    /// RMS reprojection error (px).
    pub rms_px: f64,
    /// What `--detector auto` chose and the held-out errors it chose by.
    pub detector: Option<super::choose::DetectorChoice>,
    /// The uncertainty.
    pub uncertainty: ProfileUncertainty,
    /// Per input view.
    pub views: Vec<ProfileView>,
    /// Warnings, as text.
    pub warnings: Vec<String>,
}

/// The uncertainty section of the profile.
#[derive(Debug, serde::Serialize)]
pub struct ProfileUncertainty {
    /// Corner noise estimated from the residuals, σ̂ = √(SSR/dof) (px).
    pub corner_sigma_px: f64,
    /// Degrees of freedom, 2N − P.
    pub dof: usize,
    /// Parameter names.
    pub parameters: Vec<String>,
    /// Their 1σ.
    pub stdev: Vec<f64>,
    /// The covariance, row-major.
    pub covariance: Vec<f64>,
    /// OpenCV's own 1σ of fx, fy, cx, cy, for comparison.
    pub opencv_stdev_fx_fy_cx_cy: Option<Vec<f64>>,
    /// Largest projection 1σ over the image (px).
    pub projection_sigma_max_px: f64,
    /// RMS of the projection 1σ over the image (px).
    pub projection_sigma_rms_px: f64,
}

/// One input view in the profile.
#[derive(Debug, serde::Serialize)]
pub struct ProfileView {
    /// Its name.
    pub name: String,
    /// RMS in the screening fit (px).
    pub rms_px: f64,
    /// Flagged as an outlier.
    pub outlier: bool,
    /// Used in the final fit.
    pub used: bool,
}

impl Profile {
    /// The profile of a calibration; `proj` is the projection-uncertainty (max, rms).
    pub fn new(source: &str, c: &Calibration, proj: (f64, f64)) -> Profile {
        let (dm, k) = distortion_parts(&c.model.distortion);
        let cov = &c.covariance;
        Profile {
            source: source.to_string(),
            lens_model: c.lens.name().to_string(),
            distortion_model: dm.to_string(),
            fx: c.model.fx,
            fy: c.model.fy,
            cx: c.model.cx,
            cy: c.model.cy,
            distortion: k,
            image_width: c.model.width,
            image_height: c.model.height,
            fix_aspect: c.fix_aspect,
            rms_px: c.rms,
            detector: c.detector.clone(),
            uncertainty: ProfileUncertainty {
                corner_sigma_px: cov.sigma_px,
                dof: cov.dof,
                parameters: cov.names.clone(),
                stdev: (0..cov.names.len()).map(|i| cov.stdev(i)).collect(),
                covariance: cov.matrix.clone(),
                opencv_stdev_fx_fy_cx_cy: c.opencv_stdev.map(|s| s.to_vec()),
                projection_sigma_max_px: proj.0,
                projection_sigma_rms_px: proj.1,
            },
            views: c
                .screening
                .iter()
                .map(|(name, rms, outlier)| ProfileView {
                    name: name.clone(),
                    rms_px: *rms,
                    outlier: *outlier,
                    used: c.views.iter().any(|v| &v.name == name),
                })
                .collect(),
            warnings: c.warnings.iter().map(|w| w.to_string()).collect(),
        }
    }

    /// As TOML text.
    pub fn to_toml(&self) -> Result<String, Error> {
        toml::to_string(self).map_err(|e| Error::encode("TOML", e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stereo_yml_round_trips_and_rejects_a_non_rotation() {
        let rl = crate::geom::Rigid {
            rotation: glam::DMat3::from_rotation_y(0.01) * glam::DMat3::from_rotation_x(-0.005),
            translation: glam::DVec3::new(-0.064, 0.0004, 0.001),
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("stereo.yml");
        std::fs::write(&p, stereo_yml(&rl, 0.1, 12)).unwrap();
        let back = read_stereo_yml(&p).unwrap();
        assert!((back.rotation - rl.rotation)
            .to_cols_array()
            .iter()
            .all(|v| v.abs() < 1e-12));
        assert!((back.translation - rl.translation).length() < 1e-12);
        let bad = crate::geom::Rigid {
            rotation: glam::DMat3::from_diagonal(glam::DVec3::new(1.0, 2.0, 1.0)),
            ..rl
        };
        std::fs::write(&p, stereo_yml(&bad, 0.1, 12)).unwrap();
        assert!(read_stereo_yml(&p).unwrap_err().to_string().contains("not a rotation"));
    }

    #[test]
    fn camera_yml_round_trips_every_model() {
        for d in [
            Distortion::Pinhole5 {
                k: [-0.28, 0.07, 1e-3, -2e-4, 0.01],
            },
            Distortion::Rational8 {
                k: [0.1, 0.2, 0.0, 0.0, 0.3, 0.4, 0.5, 0.6],
            },
            Distortion::Fisheye4 {
                k: [0.01, -0.002, 3e-4, 0.0],
            },
        ] {
            let m = CameraModel {
                fx: 535.9,
                fy: 535.8,
                cx: 342.3,
                cy: 235.6,
                distortion: d,
                width: 640,
                height: 480,
            };
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("camera.yml");
            std::fs::write(&p, camera_yml(&m, 0.39, &[0.3, 1.18])).unwrap();
            assert_eq!(read_camera_yml(&p).unwrap(), m);
        }
    }

    #[test]
    fn camera_matrix_is_not_read_from_new_camera_matrix() {
        // OpenCV tools write the undistortion's `new_camera_matrix` too; before
        // the whole-key match it was read as the camera matrix when it came first.
        let text = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n\
            new_camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n\
               data: [ 400., 0., 320., 0., 400., 240., 0., 0., 1. ]\n\
            camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n\
               data: [ 535.9, 0., 342.3, 0., 535.8, 235.6, 0., 0., 1. ]\n\
            distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n\
               data: [ -0.28, 0.07, 1e-3, -2e-4, 0.01 ]\n";
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("camera.yml");
        std::fs::write(&p, text).unwrap();
        let m = read_camera_yml(&p).unwrap();
        assert_eq!((m.fx, m.fy, m.cx, m.cy), (535.9, 535.8, 342.3, 235.6));
        // Only a whole key at a line's start matches.
        assert_eq!(
            yml_key_line("xcamera_matrix: 1\n camera_matrix: 2\n", "camera_matrix"),
            Some(19)
        );
        assert_eq!(yml_key_line("camera_matrix_2: 1\n", "camera_matrix"), None);
    }

    #[test]
    fn broken_camera_files_name_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("camera.yml");
        std::fs::write(&p, "%YAML:1.0\nimage_width: 640\nimage_height: 480\n").unwrap();
        assert!(read_camera_yml(&p).unwrap_err().to_string().contains("camera_matrix"));
        std::fs::write(
            &p,
            "image_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   data: [ 1, 0, x ]\n",
        )
        .unwrap();
        assert!(read_camera_yml(&p).unwrap_err().to_string().contains("non-number"));
    }
}
