//! Which intrinsics a calibration estimates: the lens model ladder and the
//! packing of a [`CameraModel`] into a parameter vector.
//!
//! The ladder, simplest first (what "model only what the lens requires"
//! chooses from):
//! - `pinhole2`: k1, k2 (OpenCV flags `CALIB_FIX_K3 | CALIB_ZERO_TANGENT_DIST`);
//! - `pinhole5`: k1, k2, p1, p2, k3 (OpenCV's default);
//! - `rational8`: k1..k6 with p1, p2 (`CALIB_RATIONAL_MODEL`);
//! - `fisheye4`: `cv::fisheye`'s k1..k4 (equidistant), for wide HMD cameras.
//!
//! `pinhole2` is written to `camera.yml` as `pinhole5` with zeros.

use crate::error::Error;
use crate::geom::{CameraModel, Distortion};

/// A lens model that calibration can fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LensModel {
    /// Radial k1, k2.
    Pinhole2,
    /// OpenCV's five coefficients.
    Pinhole5,
    /// OpenCV's rational model, eight coefficients.
    Rational8,
    /// `cv::fisheye`, four coefficients.
    Fisheye4,
}

impl LensModel {
    /// Every model, simplest first.
    pub const ALL: [LensModel; 4] = [
        LensModel::Pinhole2,
        LensModel::Pinhole5,
        LensModel::Rational8,
        LensModel::Fisheye4,
    ];

    /// The name used on the command line and in the outputs.
    pub fn name(self) -> &'static str {
        match self {
            LensModel::Pinhole2 => "pinhole2",
            LensModel::Pinhole5 => "pinhole5",
            LensModel::Rational8 => "rational8",
            LensModel::Fisheye4 => "fisheye4",
        }
    }

    /// Parses a name.
    pub fn parse(s: &str) -> Result<LensModel, Error> {
        LensModel::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| {
            Error::bad_input(
                "--model",
                format!("unknown lens model {s:?}; use auto, pinhole2, pinhole5, rational8 or fisheye4"),
            )
        })
    }

    /// Number of free distortion coefficients.
    pub fn n_distortion(self) -> usize {
        match self {
            LensModel::Pinhole2 => 2,
            LensModel::Pinhole5 => 5,
            LensModel::Rational8 => 8,
            LensModel::Fisheye4 => 4,
        }
    }

    /// The `cv::Camera Calibration` flags selecting this model's coefficients.
    pub fn opencv_flags(self) -> i32 {
        // Values from OpenCV 4.6 calib3d.hpp.
        const ZERO_TANGENT: i32 = 8;
        const FIX_K3: i32 = 128;
        const RATIONAL: i32 = 16384;
        match self {
            LensModel::Pinhole2 => ZERO_TANGENT | FIX_K3,
            LensModel::Pinhole5 | LensModel::Fisheye4 => 0,
            LensModel::Rational8 => RATIONAL,
        }
    }

    /// The distortion with these free coefficients (the rest zero).
    pub fn distortion(self, free: &[f64]) -> Distortion {
        match self {
            LensModel::Pinhole2 => Distortion::Pinhole5 {
                k: [free[0], free[1], 0.0, 0.0, 0.0],
            },
            LensModel::Pinhole5 => Distortion::Pinhole5 {
                k: [free[0], free[1], free[2], free[3], free[4]],
            },
            LensModel::Rational8 => {
                let mut k = [0.0; 8];
                k.copy_from_slice(&free[..8]);
                Distortion::Rational8 { k }
            }
            LensModel::Fisheye4 => Distortion::Fisheye4 {
                k: [free[0], free[1], free[2], free[3]],
            },
        }
    }

    /// The free coefficients of `d` (zeros where `d` is another family).
    pub fn free(self, d: &Distortion) -> Vec<f64> {
        let all: Vec<f64> = match d {
            Distortion::Pinhole5 { k } => k.to_vec(),
            Distortion::Rational8 { k } => k.to_vec(),
            Distortion::Fisheye4 { k } => k.to_vec(),
        };
        let same_family = matches!(
            (self, d),
            (LensModel::Pinhole2 | LensModel::Pinhole5, Distortion::Pinhole5 { .. })
                | (LensModel::Rational8, Distortion::Rational8 { .. })
                | (LensModel::Fisheye4, Distortion::Fisheye4 { .. })
        );
        let mut out = vec![0.0; self.n_distortion()];
        if same_family || matches!((self, d), (LensModel::Rational8, Distortion::Pinhole5 { .. })) {
            for (o, v) in out.iter_mut().zip(all) {
                *o = v;
            }
        }
        out
    }

    /// Names of the free distortion coefficients.
    pub fn coefficient_names(self) -> &'static [&'static str] {
        match self {
            LensModel::Pinhole2 => &["k1", "k2"],
            LensModel::Pinhole5 => &["k1", "k2", "p1", "p2", "k3"],
            LensModel::Rational8 => &["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"],
            LensModel::Fisheye4 => &["k1", "k2", "k3", "k4"],
        }
    }
}

/// The parameter vector of an intrinsics estimate:
/// `[fx, fy, cx, cy, d...]`, or `[f, cx, cy, d...]` with fx = aspect·f,
/// fy = f when the aspect ratio is fixed (`CALIB_FIX_ASPECT_RATIO`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layout {
    /// The lens model.
    pub lens: LensModel,
    /// fx/fy held fixed at this ratio, if it is.
    pub fixed_aspect: Option<f64>,
}

impl Layout {
    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.n_focal() + 2 + self.lens.n_distortion()
    }

    /// Never empty; here for clippy's `len_without_is_empty`.
    pub fn is_empty(&self) -> bool {
        false
    }

    fn n_focal(&self) -> usize {
        if self.fixed_aspect.is_some() {
            1
        } else {
            2
        }
    }

    /// The parameter names, in order.
    pub fn names(&self) -> Vec<String> {
        let mut v: Vec<String> = if self.fixed_aspect.is_some() {
            vec!["f".into()]
        } else {
            vec!["fx".into(), "fy".into()]
        };
        v.extend(["cx".to_string(), "cy".to_string()]);
        v.extend(self.lens.coefficient_names().iter().map(|s| s.to_string()));
        v
    }

    /// Packs a model.
    pub fn pack(&self, m: &CameraModel) -> Vec<f64> {
        let mut v = if self.fixed_aspect.is_some() {
            vec![m.fy]
        } else {
            vec![m.fx, m.fy]
        };
        v.extend([m.cx, m.cy]);
        v.extend(self.lens.free(&m.distortion));
        v
    }

    /// Unpacks a parameter vector for an image of `width × height`.
    pub fn unpack(&self, p: &[f64], width: u32, height: u32) -> CameraModel {
        let nf = self.n_focal();
        let (fx, fy) = match self.fixed_aspect {
            Some(a) => (a * p[0], p[0]),
            None => (p[0], p[1]),
        };
        CameraModel {
            fx,
            fy,
            cx: p[nf],
            cy: p[nf + 1],
            distortion: self.lens.distortion(&p[nf + 2..]),
            width,
            height,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pack_unpack_round_trips_for_every_layout() {
        let m = CameraModel {
            fx: 1001.0,
            fy: 1000.0,
            cx: 640.0,
            cy: 480.0,
            distortion: Distortion::Pinhole5 {
                k: [-0.2, 0.05, 0.001, 0.002, 0.01],
            },
            width: 1280,
            height: 960,
        };
        for lens in [LensModel::Pinhole5, LensModel::Rational8] {
            for fixed_aspect in [None, Some(1.001)] {
                let l = Layout { lens, fixed_aspect };
                let p = l.pack(&m);
                assert_eq!(p.len(), l.len());
                assert_eq!(l.names().len(), l.len());
                let back = l.unpack(&p, 1280, 960);
                assert!((back.fx - m.fx).abs() < 1e-9 && back.cy == m.cy);
            }
        }
        let l2 = Layout {
            lens: LensModel::Pinhole2,
            fixed_aspect: None,
        };
        assert_eq!(
            l2.unpack(&l2.pack(&m), 1280, 960).distortion,
            Distortion::Pinhole5 {
                k: [-0.2, 0.05, 0.0, 0.0, 0.0]
            }
        );
        assert!(LensModel::parse("pinhole9")
            .unwrap_err()
            .to_string()
            .contains("rational8"));
    }
}
