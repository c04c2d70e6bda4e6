//! Merging views of the ball taken from different directions (HDRShop's
//! two-view light probe: two shots 90° apart around the ball).
//!
//! A single view loses the blind spot straight behind the ball, and shows
//! the camera and the photographer; both are masked by the unwrap
//! ([`super::unwrap::Unwrapped::masked`], reliability 0). A second view from
//! 90° away sees those directions near its ball's centre, where sampling is
//! best, and its own blind spot and camera are where the first view is
//! good. Each view is unwrapped into the same world frame (through its own
//! camera pose), and per texel
//!
//!   L = Σ_k r_k L_k / Σ_k r_k,
//!
//! with r_k the view's reliability (its sampling rate relative to its ball's
//! centre, 0 where masked) — so each direction is taken mostly from the view
//! that samples it best, and blends smoothly where both are comparable. A
//! texel masked in every view stays masked, holding the mean of the views'
//! fills. Both views must be in the same radiance units (one camera, one
//! response, the same reflectance).

use super::unwrap::Unwrapped;
use crate::envmap::LatLongMap;
use crate::error::Error;

/// Merges world-frame unwrapped views of one ball (same size).
pub fn merge_views(views: &[&Unwrapped]) -> Result<Unwrapped, Error> {
    let first = views
        .first()
        .ok_or_else(|| Error::invalid("the views", "none to merge"))?;
    let (w, h) = (first.map.width, first.map.height);
    if let Some(v) = views.iter().find(|v| (v.map.width, v.map.height) != (w, h)) {
        return Err(Error::invalid(
            "the views",
            format!(
                "views differ in size ({}×{} against {w}×{h}): unwrap them at one width",
                v.map.width, v.map.height
            ),
        ));
    }
    let n = (w * h) as usize;
    let mut data = vec![[0f32; 3]; n];
    let mut reliability = vec![0f32; n];
    let mut masked = vec![false; n];
    for k in 0..n {
        let weight: f32 = views.iter().map(|v| v.reliability[k]).sum();
        if weight > 0.0 {
            data[k] = std::array::from_fn(|c| {
                views.iter().map(|v| v.reliability[k] * v.map.pixels[k][c]).sum::<f32>() / weight
            });
            reliability[k] = views.iter().map(|v| v.reliability[k]).fold(0.0, f32::max);
        } else {
            data[k] =
                std::array::from_fn(|c| views.iter().map(|v| v.map.pixels[k][c]).sum::<f32>() / views.len() as f32);
            masked[k] = true;
        }
    }
    Ok(Unwrapped {
        map: LatLongMap::new(w, h, data),
        reliability,
        masked,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::sim::scene::{rig_pose, BallParams, Scene};
    use crate::envmap::{Environment, ProceduralSky};
    use crate::geom::CameraModel;
    use crate::probe::unwrap::{unwrap, Projection, UnwrapOptions};

    fn view(env: &Environment, yaw_deg: f64) -> Unwrapped {
        let cam = CameraModel::ideal(400, 400, 836.0);
        // The default camera body (3 cm at 25 cm): its reflection is masked.
        let ball = BallParams::default();
        let pose = rig_pose(ball.distance_m, yaw_deg.to_radians(), 0.0);
        let scene = Scene {
            camera: &cam,
            world_from_cam: pose,
            ball: &ball,
            env,
            flat: None,
            cards: &[],
        };
        let mut opts = UnwrapOptions::new(
            256,
            Projection::Perspective {
                camera: cam.clone(),
                ball_radius_m: ball.radius_m,
            },
            pose,
        );
        opts.reflectance = ball.reflectance;
        opts.camera_mask_deg = (ball.camera_body_radius_m / ball.distance_m).atan().to_degrees() + 1.0;
        unwrap(&scene.render(2).pixels, 400, 400, &scene.ball_circle(), &opts).unwrap()
    }

    /// Median relative error (luminance) against the truth over texels `keep`.
    fn median_error(map: &LatLongMap, truth: &LatLongMap, keep: &dyn Fn(usize) -> bool) -> (f64, usize) {
        let lum = crate::envmap::luminance;
        let mut e: Vec<f64> = (0..map.pixels.len())
            .filter(|&k| keep(k))
            .map(|k| (lum(map.pixels[k]) / lum(truth.pixels[k]) - 1.0).abs())
            .collect();
        e.sort_by(f64::total_cmp);
        (e.get(e.len() / 2).copied().unwrap_or(f64::NAN), e.len())
    }

    #[test]
    fn a_second_view_at_90_degrees_fills_the_blind_spot_and_the_camera() {
        let env = Environment::Procedural(ProceduralSky::default());
        let truth = env.to_latlong(256, 128, 2);
        let (a, b) = (view(&env, 0.0), view(&env, 90.0));
        let m = merge_views(&[&a, &b]).unwrap();
        let holes_a = a.masked.iter().filter(|v| **v).count();
        let holes_m = m.masked.iter().filter(|v| **v).count();
        // Only directions both views miss stay masked: none, here.
        assert!(holes_a > 200, "view A must have a blind spot and a camera: {holes_a}");
        assert_eq!(
            holes_m,
            (0..m.masked.len()).filter(|&k| a.masked[k] && b.masked[k]).count()
        );
        assert!(holes_m * 20 < holes_a, "merged holes {holes_m} against {holes_a}");
        // Where A was blind, the merge now matches the sky as well as A does
        // where it sees (A's fill there is a guess).
        let (e_fill_a, n) = median_error(&a.map, &truth, &|k| a.masked[k] && !m.masked[k]);
        let (e_merged, _) = median_error(&m.map, &truth, &|k| a.masked[k] && !m.masked[k]);
        let (e_seen, _) = median_error(&a.map, &truth, &|k| !a.masked[k]);
        assert!(n > 200, "{n}");
        assert!(
            e_merged < 0.03 && e_merged < 0.5 * e_fill_a.max(0.01) + e_seen,
            "A's fill {e_fill_a}, merged {e_merged}, A where seen {e_seen}"
        );
        // And nowhere is the merge worse than the better view by much.
        let (e_all, _) = median_error(&m.map, &truth, &|k| !m.masked[k]);
        assert!(e_all <= e_seen * 1.2 + 0.002, "merged {e_all} against A's {e_seen}");
    }

    #[test]
    fn views_of_different_sizes_are_an_error() {
        let env = Environment::Procedural(ProceduralSky::default());
        let a = view(&env, 0.0);
        let small = Unwrapped {
            map: LatLongMap::new(4, 2, vec![[1.0; 3]; 8]),
            reliability: vec![1.0; 8],
            masked: vec![false; 8],
        };
        let e = merge_views(&[&a, &small]).unwrap_err();
        assert!(e.to_string().contains("one width"), "{e}");
        assert!(merge_views(&[]).is_err());
    }
}
