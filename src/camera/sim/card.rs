//! Cards: printed planar targets in the simulated scene — the ArUco marker
//! standing beside the ball, the calibration board an operator holds up.
//!
//! A card is a [`Target`] (reflectance ρ(x, y) over the plane z = 0 of its
//! own frame) at a pose in the camera frame. It is Lambertian and lit by the
//! distant environment, so its radiance is
//!
//!   L(x, y) = ρ(x, y) · E(n) / π,   E(n) = ∫ L_env(ω) max(0, n·ω) dω,
//!
//! n its normal in the world (Lambert's law; e.g. Pharr, Jakob & Humphreys,
//! *PBRT* 4th ed., §4.3 and §9.2). E is summed over a 128 × 64 lat-long of
//! the environment, each texel the mean of 8 × 8 samples and weighted by
//! its solid angle ([`Irradiance`]). The ball's shadow on the card and the
//! card's light on the ball's surroundings are not modelled; the card does
//! hide what is behind it, from the camera and in the ball's reflection.
//!
//! Every planar target the simulator shows goes through [`Card::hit`]: the
//! cards of the traced scene ([`super::scene`]), a card held in front of a
//! streaming camera ([`composite`]) and the grey calibration views of
//! [`super::views`].

use std::sync::Arc;

use glam::DVec3;
use rayon::prelude::*;

use super::scene::RadianceImage;
use super::views::RayMap;
use crate::envmap::{latlong_uv_to_dir, texel_center_uv, Environment};
use crate::geom::Rigid;
use crate::image::Target;

/// A printed card at a pose, with its light.
#[derive(Clone)]
pub struct Card {
    cam_from_card: Rigid,
    card_from_cam: Rigid,
    target: Arc<dyn Target>,
    light: [f32; 3],
}

impl std::fmt::Debug for Card {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Card")
            .field("cam_from_card", &self.cam_from_card)
            .field("light", &self.light)
            .finish_non_exhaustive()
    }
}

impl Card {
    /// `target` at `cam_from_card`, its reflectance 1 seen at radiance
    /// `light` (E/π per channel; [`Irradiance::card_light`]).
    pub fn new(target: Arc<dyn Target>, cam_from_card: Rigid, light: [f32; 3]) -> Card {
        Card {
            card_from_cam: cam_from_card.inverse(),
            cam_from_card,
            target,
            light,
        }
    }

    /// `target` at `cam_from_card`, lit on the face the camera sees: its
    /// light is E(n)/π, n that face's normal in the world
    /// (`world_from_cam`).
    pub fn facing(target: Arc<dyn Target>, cam_from_card: Rigid, world_from_cam: &Rigid, irr: &Irradiance) -> Card {
        let mut n = cam_from_card.rotate(DVec3::Z);
        if n.dot(cam_from_card.translation) > 0.0 {
            n = -n;
        }
        let light = irr.card_light(world_from_cam.rotate(n));
        Card::new(target, cam_from_card, light)
    }

    /// The card's pose in the camera frame.
    pub fn cam_from_card(&self) -> &Rigid {
        &self.cam_from_card
    }

    /// The nearest hit of the ray o + t·d (camera frame, t > 0; `d` need
    /// not be unit, t is in its units): (t, reflectance there).
    pub fn hit(&self, o: DVec3, d: DVec3) -> Option<(f64, f32)> {
        plane_hit(&self.card_from_cam, self.target.as_ref(), o, d)
    }

    /// Radiance of the card where its reflectance is `rho`.
    pub fn radiance(&self, rho: f32) -> [f32; 3] {
        self.light.map(|l| l * rho)
    }
}

/// The hit of the ray o + t·d (camera frame, t > 0) with `target` laid on
/// the plane z = 0 of the frame `card_from_cam` maps into: (t, reflectance).
/// The one ray–target intersection of the simulator.
pub fn plane_hit(card_from_cam: &Rigid, target: &dyn Target, o: DVec3, d: DVec3) -> Option<(f64, f32)> {
    let o = card_from_cam.apply(o);
    let d = card_from_cam.rotate(d);
    if d.z.abs() < 1e-12 {
        return None;
    }
    let t = -o.z / d.z;
    if !(t > 1e-9) {
        return None;
    }
    let p = o + d * t;
    target.reflectance(p.x, p.y).map(|r| (t, r))
}

/// The nearest card hit along o + t·d among `cards`: (t, radiance).
pub fn nearest(cards: &[Card], o: DVec3, d: DVec3) -> Option<(f64, [f32; 3])> {
    cards
        .iter()
        .filter_map(|c| c.hit(o, d).map(|(t, rho)| (t, c.radiance(rho))))
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

/// The environment's irradiance on a plane of any orientation (see the
/// module docs): E(n) = Σ_texels L_i · max(0, n·ω_i) · ΔΩ_i.
#[derive(Clone, Debug)]
pub struct Irradiance {
    /// (ω_i, L_i ΔΩ_i) per texel.
    texels: Vec<(DVec3, [f64; 3])>,
}

impl Irradiance {
    /// Tabulates `env` (128 × 64 texels of 8 × 8 samples).
    pub fn of(env: &Environment) -> Irradiance {
        let map = env.to_latlong(128, 64, 8);
        let mut texels = Vec::with_capacity(128 * 64);
        for j in 0..map.height {
            let dw = map.texel_solid_angle(j);
            for i in 0..map.width {
                let (u, v) = texel_center_uv(i, j, map.width, map.height);
                let l = map.pixels[(j * map.width + i) as usize];
                texels.push((latlong_uv_to_dir(u, v), l.map(|c| c as f64 * dw)));
            }
        }
        Irradiance { texels }
    }

    /// E(n) for a unit world-frame normal `n`.
    pub fn on(&self, n: DVec3) -> [f64; 3] {
        let mut e = [0.0; 3];
        for (w, l) in &self.texels {
            let c = n.dot(*w);
            if c > 0.0 {
                for k in 0..3 {
                    e[k] += l[k] * c;
                }
            }
        }
        e
    }

    /// E(n)/π: the radiance of a white (ρ = 1) Lambertian card of world normal `n`.
    pub fn card_light(&self, n: DVec3) -> [f32; 3] {
        self.on(n).map(|e| (e / std::f64::consts::PI) as f32)
    }
}

/// `base` with `card` held in front of everything in it: of each pixel's
/// ss × ss rays ([`RayMap`]), those that hit the card see it and the rest
/// see the pixel's traced radiance. (Exact for a card nearer than the
/// scene; the traced pixel is taken as uniform where the card's edge
/// crosses it.)
pub fn composite(base: &RadianceImage, rays: &RayMap, card: &Card) -> RadianceImage {
    let (w, h) = (base.width as usize, base.height as usize);
    let n = (rays.supersample() * rays.supersample()) as f32;
    let rows: Vec<(Vec<[f32; 3]>, Vec<f32>)> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut rad = Vec::with_capacity(w);
            let mut cov = Vec::with_capacity(w);
            for x in 0..w {
                let k = y * w + x;
                let (mut acc, mut hits) = ([0f32; 3], 0u32);
                for d in rays.pixel(x, y) {
                    if let Some((_, rho)) = card.hit(DVec3::ZERO, d) {
                        hits += 1;
                        let l = card.radiance(rho);
                        for c in 0..3 {
                            acc[c] += l[c];
                        }
                    }
                }
                let miss = 1.0 - hits as f32 / n;
                rad.push(std::array::from_fn(|c| acc[c] / n + miss * base.pixels[k][c]));
                cov.push(base.ball_coverage[k] * miss);
            }
            (rad, cov)
        })
        .collect();
    let (mut pixels, mut ball_coverage) = (Vec::with_capacity(w * h), Vec::with_capacity(w * h));
    for (r, c) in rows {
        pixels.extend(r);
        ball_coverage.extend(c);
    }
    RadianceImage {
        width: base.width,
        height: base.height,
        pixels,
        ball_coverage,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::{LatLongMap, ProceduralSky};
    use glam::DMat3;

    struct White;
    impl Target for White {
        fn reflectance(&self, x: f64, y: f64) -> Option<f32> {
            (x.abs() <= 0.1 && y.abs() <= 0.1).then_some(1.0)
        }
    }

    #[test]
    fn a_uniform_sky_lights_a_card_at_its_own_radiance() {
        // E = π L for a uniform environment L, whatever the normal, so a
        // white Lambertian card is seen at L.
        let env = Environment::LatLong(LatLongMap::new(16, 8, vec![[2.0, 1.0, 0.5]; 128]));
        let irr = Irradiance::of(&env);
        for n in [DVec3::Y, DVec3::X, DVec3::new(0.3, -0.5, 0.8).normalize()] {
            let l = irr.card_light(n);
            for (got, want) in l.iter().zip([2.0f32, 1.0, 0.5]) {
                assert!((got - want).abs() < 2e-3 * want, "{n}: {l:?}");
            }
        }
    }

    #[test]
    fn a_sun_lights_a_card_by_the_cosine_law() {
        // Only the sun, whose E on a facing card is L_sun · Ω_sun (within
        // the tabulation's sampling of a 1.5° disc).
        let sky = ProceduralSky::default();
        let sun = DVec3::from_array(sky.sun_direction);
        let only_sun = |d: DVec3| if d.dot(sun) >= sky.sun_radius.cos() { 1.0 } else { 0.0 };
        let env = Environment::LatLong(LatLongMap::new(
            2048,
            1024,
            (0..2048 * 1024)
                .map(|k| {
                    let (u, v) = texel_center_uv(k % 2048, k / 2048, 2048, 1024);
                    [only_sun(latlong_uv_to_dir(u, v)) as f32; 3]
                })
                .collect(),
        ));
        let irr = Irradiance::of(&env);
        let omega = std::f64::consts::TAU * (1.0 - sky.sun_radius.cos());
        let facing = irr.on(sun)[0];
        assert!((facing - omega).abs() < 0.08 * omega, "{facing} vs {omega}");
        // Turned 60° away: half of it.
        let side = sun.any_orthonormal_vector();
        let turned = irr.on(sun * 0.5 + side * 0.75f64.sqrt())[0];
        assert!((turned - 0.5 * facing).abs() < 0.08 * facing, "{turned} vs {facing}");
        assert!(irr.on(-sun)[0] == 0.0);
    }

    #[test]
    fn a_ray_hits_a_turned_card_where_the_plane_is() {
        // A card 1 m ahead, turned 30° about the camera's y axis.
        let pose = Rigid {
            rotation: DMat3::from_rotation_y(30f64.to_radians()),
            translation: DVec3::new(0.0, 0.0, 1.0),
        };
        let card = Card::new(Arc::new(White), pose, [1.0; 3]);
        let (t, rho) = card.hit(DVec3::ZERO, DVec3::Z).unwrap();
        assert!((t - 1.0).abs() < 1e-12 && rho == 1.0);
        // Off to the side the plane is nearer or farther: x = t·0.05, z = t,
        // on the plane n·(p − c) = 0 with n = (sin 30°, 0, cos 30°).
        let d = DVec3::new(0.05, 0.0, 1.0);
        let (t, _) = card.hit(DVec3::ZERO, d).unwrap();
        let n = pose.rotate(DVec3::Z);
        assert!((n.dot(d * t - pose.translation)).abs() < 1e-12);
        // Behind the camera and beside the card: no hit.
        assert!(card.hit(DVec3::ZERO, -DVec3::Z).is_none());
        assert!(card.hit(DVec3::ZERO, DVec3::new(0.5, 0.0, 1.0)).is_none());
    }
}
