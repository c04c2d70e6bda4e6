//! Residuals, the intrinsics' covariance and the projection uncertainty.
//!
//! **Covariance.** Calibration minimises Σ‖q̂(θ, poseᵥ, Xᵢ) − qᵢ‖² over the
//! intrinsics θ and a pose per view. Near the optimum, with independent
//! isotropic corner noise σ, the estimate's covariance is
//! σ² (JᵀJ)⁻¹ (Gauss–Markov; Hartley & Zisserman, *Multiple View Geometry*,
//! 2nd ed., §5.2.3). σ is unknown, so it is estimated from the residuals with
//! the right degrees of freedom, σ̂² = SSR / (2N − P), N corners and
//! P = |θ| + 6V parameters. Dividing by 2N instead (as a plain RMS does)
//! under-states σ when views are few. J is sparse: each pose touches only its
//! view's residuals. With U = Σ J_θᵀJ_θ, Wᵥ = J_θᵀJ_pᵥ, Vᵥ = J_pᵥᵀJ_pᵥ the
//! intrinsics' block of the inverse is the inverse of the Schur complement
//! S = U − Σᵥ Wᵥ Vᵥ⁻¹ Wᵥᵀ. Columns are scaled to unit norm before factoring
//! (Jacobi scaling), because fx ~ 10³ and k3 ~ 10⁻¹ share one matrix.
//! J is by central differences of [`CameraModel::project`], the same code
//! that every other stage projects with.
//!
//! **Projection uncertainty.** For a pixel q the ray v = unproject(q) is held
//! fixed in the camera frame and projected through the perturbed intrinsics:
//! Σ_q = J_q Σ_θ J_qᵀ with J_q = ∂q/∂θ (2 × P). The map reports
//! √λ_max(Σ_q), the 1σ error in the worst direction, in pixels (as mrcal's
//! `worst_direction_stdev`). It does not include the uncertainty of the
//! camera's pose in the world, which a marker solve adds later.

use glam::{DVec2, DVec3};

use super::model::Layout;
use crate::error::Error;
use crate::geom::{CameraModel, Rigid};
use crate::linalg::spd_inverse;

/// The corners seen in one view.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewObs {
    /// Where the view came from (a file name, or `sim-view-N`).
    pub name: String,
    /// Board-frame points.
    pub object: Vec<DVec3>,
    /// Their detected pixels (OpenCV convention).
    pub image: Vec<DVec2>,
}

/// Reprojection residuals (projected − observed) of one view.
pub fn view_residuals(model: &CameraModel, pose: &Rigid, v: &ViewObs) -> Vec<DVec2> {
    v.object
        .iter()
        .zip(&v.image)
        .map(|(x, q)| model.project(pose.apply(*x)).map_or(DVec2::splat(1e6), |p| p - *q))
        .collect()
}

/// Root-mean-square length of residual vectors, as OpenCV reports per view.
pub fn rms(res: &[DVec2]) -> f64 {
    if res.is_empty() {
        return 0.0;
    }
    (res.iter().map(|r| r.length_squared()).sum::<f64>() / res.len() as f64).sqrt()
}

/// The intrinsics' estimated covariance.
#[derive(Clone, Debug, PartialEq)]
pub struct Covariance {
    /// Which parameters, in order.
    pub layout: Layout,
    /// Parameter names.
    pub names: Vec<String>,
    /// Parameter values.
    pub values: Vec<f64>,
    /// P × P, row-major, in the parameters' units.
    pub matrix: Vec<f64>,
    /// σ̂, the corner noise estimated from the residuals (px).
    pub sigma_px: f64,
    /// Degrees of freedom 2N − P.
    pub dof: usize,
}

impl Covariance {
    /// The 1σ of parameter `i`.
    pub fn stdev(&self, i: usize) -> f64 {
        self.matrix[i * self.names.len() + i].sqrt()
    }
}

fn jac_intrinsics(layout: &Layout, p: &[f64], w: u32, h: u32, pts: &[DVec3]) -> Vec<Vec<f64>> {
    // Returns, per parameter, the 2N derivative column.
    (0..p.len())
        .map(|k| {
            let step = 1e-6 * p[k].abs().max(1e-2);
            let mut a = p.to_vec();
            let mut b = p.to_vec();
            a[k] += step;
            b[k] -= step;
            let (ma, mb) = (layout.unpack(&a, w, h), layout.unpack(&b, w, h));
            pts.iter()
                .flat_map(|x| {
                    let d = (ma.project(*x).unwrap_or_default() - mb.project(*x).unwrap_or_default()) / (2.0 * step);
                    [d.x, d.y]
                })
                .collect()
        })
        .collect()
}

pub(crate) fn jac_pose(model: &CameraModel, pose: &Rigid, obj: &[DVec3]) -> Vec<Vec<f64>> {
    let (r, t) = (pose.rvec(), pose.translation);
    (0..6)
        .map(|k| {
            let step = if k < 3 { 1e-7 } else { 1e-7 * t.length().max(1e-3) };
            let bump = |s: f64| {
                let (mut r2, mut t2) = (r, t);
                if k < 3 {
                    r2[k] += s;
                } else {
                    t2[k - 3] += s;
                }
                Rigid::from_rvec_tvec(r2, t2)
            };
            let (pa, pb) = (bump(step), bump(-step));
            obj.iter()
                .flat_map(|x| {
                    let d = (model.project(pa.apply(*x)).unwrap_or_default()
                        - model.project(pb.apply(*x)).unwrap_or_default())
                        / (2.0 * step);
                    [d.x, d.y]
                })
                .collect()
        })
        .collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The intrinsics' covariance at a solution (`model`, `poses`) of `views`.
pub fn intrinsics_covariance(
    layout: &Layout,
    model: &CameraModel,
    poses: &[Rigid],
    views: &[ViewObs],
) -> Result<Covariance, Error> {
    let p = layout.pack(model);
    let n = p.len();
    let (w, h) = (model.width, model.height);
    let n_obs: usize = views.iter().map(|v| v.object.len()).sum();
    let n_params = n + 6 * views.len();
    if 2 * n_obs <= n_params {
        return Err(Error::invalid(
            "the calibration",
            format!(
                "{} corners in {} views cannot determine {n_params} parameters; add views",
                n_obs,
                views.len()
            ),
        ));
    }
    // Per-view Jacobian blocks, then a common column scale for the intrinsics.
    // Per view: (∂r/∂θ columns, ∂r/∂pose columns).
    type Columns = Vec<Vec<f64>>;
    let blocks: Vec<(Columns, Columns)> = views
        .iter()
        .zip(poses)
        .map(|(v, pose)| {
            let cam_pts: Vec<DVec3> = v.object.iter().map(|x| pose.apply(*x)).collect();
            (
                jac_intrinsics(layout, &p, w, h, &cam_pts),
                jac_pose(model, pose, &v.object),
            )
        })
        .collect();
    let scale: Vec<f64> = (0..n)
        .map(|k| {
            let s: f64 = blocks.iter().map(|(ji, _)| dot(&ji[k], &ji[k])).sum::<f64>().sqrt();
            if s > 0.0 {
                1.0 / s
            } else {
                1.0
            }
        })
        .collect();
    let mut schur = vec![0.0; n * n];
    let mut ssr = 0.0;
    for ((ji, jp), (v, pose)) in blocks.iter().zip(views.iter().zip(poses)) {
        ssr += view_residuals(model, pose, v)
            .iter()
            .map(|r| r.length_squared())
            .sum::<f64>();
        let mut vv = [0.0; 36];
        for a in 0..6 {
            for b in 0..6 {
                vv[a * 6 + b] = dot(&jp[a], &jp[b]);
            }
        }
        let vinv = spd_inverse(&vv, 6).ok_or_else(|| {
            Error::bad_input(
                &v.name,
                "this view's pose is not determined by its corners (degenerate view); drop it",
            )
        })?;
        let wv: Vec<[f64; 6]> = (0..n)
            .map(|k| std::array::from_fn(|b| dot(&ji[k], &jp[b]) * scale[k]))
            .collect();
        for a in 0..n {
            for b in 0..n {
                let u = dot(&ji[a], &ji[b]) * scale[a] * scale[b];
                let mut c = 0.0;
                for i in 0..6 {
                    for j in 0..6 {
                        c += wv[a][i] * vinv[i * 6 + j] * wv[b][j];
                    }
                }
                schur[a * n + b] += u - c;
            }
        }
    }
    let dof = 2 * n_obs - n_params;
    let sigma2 = ssr / dof as f64;
    let inv = spd_inverse(&schur, n).ok_or_else(|| {
        Error::invalid(
            "the calibration",
            "the intrinsics are not observable from these views (singular normal matrix): \
             tilt the board, and cover the image",
        )
    })?;
    let matrix = (0..n * n)
        .map(|i| inv[i] * scale[i / n] * scale[i % n] * sigma2)
        .collect();
    Ok(Covariance {
        layout: *layout,
        names: layout.names(),
        values: p,
        matrix,
        sigma_px: sigma2.sqrt(),
        dof,
    })
}

/// 1σ projection error in the worst direction at pixel `q` (see module docs).
pub fn projection_sigma(model: &CameraModel, cov: &Covariance, q: DVec2) -> f64 {
    let v = model.unproject(q);
    let jac = jac_intrinsics(&cov.layout, &cov.values, model.width, model.height, &[v]);
    let n = jac.len();
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for a in 0..n {
        for b in 0..n {
            let c = cov.matrix[a * n + b];
            sxx += jac[a][0] * c * jac[b][0];
            sxy += jac[a][0] * c * jac[b][1];
            syy += jac[a][1] * c * jac[b][1];
        }
    }
    // Largest eigenvalue of the symmetric 2×2 [sxx sxy; sxy syy].
    let mean = 0.5 * (sxx + syy);
    let d = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
    (mean + d).max(0.0).sqrt()
}

/// Values on a regular grid of pixel centres over the image.
#[derive(Clone, Debug, PartialEq)]
pub struct PixelGrid {
    /// Samples across.
    pub nx: usize,
    /// Samples down.
    pub ny: usize,
    /// Pixel positions of the samples, row-major.
    pub at: Vec<DVec2>,
    /// The value at each.
    pub values: Vec<f64>,
}

impl PixelGrid {
    /// Evaluates `f` on an `nx × ny` grid spanning pixel 0 to the last pixel.
    pub fn sample(width: u32, height: u32, nx: usize, ny: usize, f: impl Fn(DVec2) -> f64 + Sync) -> PixelGrid {
        use rayon::prelude::*;
        let at: Vec<DVec2> = (0..ny)
            .flat_map(|j| {
                (0..nx).map(move |i| {
                    DVec2::new(
                        i as f64 * (width - 1) as f64 / (nx - 1).max(1) as f64,
                        j as f64 * (height - 1) as f64 / (ny - 1).max(1) as f64,
                    )
                })
            })
            .collect();
        let values = at.par_iter().map(|q| f(*q)).collect();
        PixelGrid { nx, ny, at, values }
    }

    /// Largest value.
    pub fn max(&self) -> f64 {
        self.values.iter().cloned().fold(0.0, f64::max)
    }

    /// Largest value at the samples where `keep` holds.
    pub fn max_where(&self, keep: impl Fn(DVec2) -> bool) -> f64 {
        self.at
            .iter()
            .zip(&self.values)
            .filter(|(q, _)| keep(**q))
            .map(|(_, v)| *v)
            .fold(0.0, f64::max)
    }

    /// Root mean square.
    pub fn rms(&self) -> f64 {
        (self.values.iter().map(|v| v * v).sum::<f64>() / self.values.len().max(1) as f64).sqrt()
    }
}

/// The projection-uncertainty map.
pub fn uncertainty_map(model: &CameraModel, cov: &Covariance, nx: usize, ny: usize) -> PixelGrid {
    PixelGrid::sample(model.width, model.height, nx, ny, |q| projection_sigma(model, cov, q))
}

/// How far `fit` moves each pixel's ray against `truth`: |fit.project(truth.unproject(q)) − q|.
pub fn projection_difference(fit: &CameraModel, truth: &CameraModel, nx: usize, ny: usize) -> PixelGrid {
    PixelGrid::sample(truth.width, truth.height, nx, ny, |q| {
        fit.project(truth.unproject(q))
            .map_or(f64::INFINITY, |p| (p - q).length())
    })
}

/// [`projection_difference`] after the rotation that best aligns the two
/// cameras: a principal-point error is nearly a rotation of the camera, which
/// any pose solve (a marker, the board) absorbs, so what a user sees is the
/// difference left after it. This is mrcal's "implied transformation"
/// (rotation only, for rays at infinity). The rotation R minimises
/// Σ_q |fit.project(R·truth.unproject(q)) − q|² by Gauss–Newton.
pub fn projection_difference_aligned(fit: &CameraModel, truth: &CameraModel, nx: usize, ny: usize) -> PixelGrid {
    let grid = PixelGrid::sample(truth.width, truth.height, nx, ny, |_| 0.0);
    let rays: Vec<DVec3> = grid.at.iter().map(|q| truth.unproject(*q)).collect();
    let resid = |r: DVec3| -> Vec<f64> {
        let m = crate::geom::rotation_from_rvec(r);
        rays.iter()
            .zip(&grid.at)
            .flat_map(|(v, q)| {
                let p = fit.project(m * *v).unwrap_or(DVec2::splat(1e6)) - *q;
                [p.x, p.y]
            })
            .collect()
    };
    let mut r = DVec3::ZERO;
    for _ in 0..10 {
        let r0 = resid(r);
        let h = 1e-7;
        let cols: Vec<Vec<f64>> = (0..3)
            .map(|k| {
                let mut d = DVec3::ZERO;
                d[k] = h;
                resid(r + d).iter().zip(&r0).map(|(a, b)| (a - b) / h).collect()
            })
            .collect();
        let Some(step) = crate::linalg::gauss_newton_step(&cols, &r0) else {
            break;
        };
        let step = DVec3::new(step[0], step[1], step[2]);
        r += step;
        if step.length() < 1e-12 {
            break;
        }
    }
    let m = crate::geom::rotation_from_rvec(r);
    let values = rays
        .iter()
        .zip(&grid.at)
        .map(|(v, q)| fit.project(m * *v).map_or(f64::INFINITY, |p| (p - *q).length()))
        .collect();
    PixelGrid { values, ..grid }
}
