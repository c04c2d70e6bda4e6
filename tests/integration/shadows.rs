//! Soft shadows on the catcher plane by differential rendering, against
//! the analytic answer: a disc light of angular radius α seen past a
//! straight edge at height h is cut by the segment of a disc of radius
//! h·tan α (similar triangles), so the visible fraction at signed distance
//! s outside the edge is 1 − (acos(s/R) − (s/R)√(1 − (s/R)²))/π.

use std::f64::consts::{PI, TAU};

use glam::{DMat3, DVec3};
use lightprobe::envmap::LatLongMap;
use lightprobe::geom::{CameraModel, Rigid};
use lightprobe::illum::lights::Light;
use lightprobe::render::gpu::Gpu;
use lightprobe::render::mesh::Mesh;
use lightprobe::render::shade::{Object, Renderer};
use lightprobe::render::shadow::Catcher;

/// World: +Y up, the ground at y = 0; the camera 1.44 m from the origin,
/// looking down at it.
struct Stage {
    cam: CameraModel,
    world_from_cam: DMat3,
    eye: DVec3,
}

impl Stage {
    fn new() -> Stage {
        let eye = DVec3::new(0.0, 0.8, -1.2);
        Stage {
            cam: CameraModel::ideal(320, 240, 300.0),
            world_from_cam: Rigid::looking_along(-eye.normalize()).rotation,
            eye,
        }
    }
    fn cam_from_world(&self, p: DVec3) -> DVec3 {
        self.world_from_cam.transpose() * (p - self.eye)
    }
    fn object<'a>(&self, mesh: &'a Mesh, at: DVec3) -> Object<'a> {
        let r = self.world_from_cam.transpose();
        Object::new(
            mesh,
            Rigid {
                rotation: r,
                translation: self.cam_from_world(at),
            },
            DMat3::IDENTITY,
        )
    }
    fn catcher(&self) -> Catcher {
        Catcher::plane(
            self.cam_from_world(DVec3::ZERO),
            self.world_from_cam.transpose() * DVec3::Y,
        )
    }
    /// The ground point seen at pixel (x, y)'s centre.
    fn ground_at(&self, x: usize, y: usize) -> DVec3 {
        let c = &self.cam;
        let ray = self.world_from_cam * DVec3::new((x as f64 - c.cx) / c.fx, (y as f64 - c.cy) / c.fy, 1.0);
        self.eye + ray * (-self.eye.y / ray.y)
    }
}

/// A light towards `dir` (world) of angular radius `alpha`, irradiance π.
fn light(dir: DVec3, alpha: f64) -> Light {
    Light {
        direction: dir.normalize().to_array(),
        irradiance: [PI; 3],
        solid_angle: TAU * (1.0 - alpha.cos()),
    }
}

/// The diffuse map of that light alone: E(n)/π = max(0, n·ω).
fn diffuse_of(l: &Light) -> LatLongMap {
    let d = DVec3::from_array(l.direction);
    crate::common::latlong_of(64, 32, |n| n.dot(d).max(0.0) as f32)
}

fn render(stage: &Stage, gpu: &Gpu, objects: &[Object], l: &Light, video: f32) -> Vec<[f32; 4]> {
    let mut r = Renderer::new(gpu, &stage.cam, &diffuse_of(l)).unwrap();
    r.set_background(&vec![[video; 3]; (stage.cam.width * stage.cam.height) as usize])
        .unwrap();
    r.set_shadows(std::slice::from_ref(l), stage.world_from_cam, Some(stage.catcher()))
        .unwrap();
    r.render(objects).unwrap()
}

#[test]
fn a_single_light_lights_the_side_facing_it_and_casts_its_shadow_opposite() {
    let gpu = Gpu::headless().expect("a Vulkan adapter (lavapipe)");
    let stage = Stage::new();
    let sphere = Mesh::sphere(0.1, 32, 64);
    let obj = stage.object(&sphere, DVec3::new(0.0, 0.1, 0.0));
    // From +x, 45° up.
    let l = light(DVec3::new(1.0, 1.0, 0.0), 0.03);
    let img = render(&stage, &gpu, &[obj], &l, 1.0);
    let w = stage.cam.width as usize;
    let (_, centre) = project_px(&stage, DVec3::new(0.0, 0.1, 0.0));
    let (mut dark, mut dark_x, mut lit_obj, mut unlit_obj) = (0usize, 0.0, Vec::new(), Vec::new());
    for (k, p) in img.iter().enumerate() {
        let (x, y) = (k % w, k / w);
        let g = stage.ground_at(x, y);
        if p[3] == 0.0 {
            assert!(p[0].is_finite() && (0.0..=1.0).contains(&p[0]), "{p:?}");
            if p[0] < 0.5 {
                dark += 1;
                dark_x += g.x;
            }
        } else {
            // The object's side towards +x (world; image right here) faces
            // the light.
            if (x as f64 - centre.x).abs() > 5.0 {
                let side = if x as f64 > centre.x {
                    &mut lit_obj
                } else {
                    &mut unlit_obj
                };
                side.push(p[0]);
            }
        }
    }
    let mean_x = dark_x / dark as f64;
    println!("shadow: {dark} px darkened, centred at world x = {mean_x:.3} m (expected −0.10 m)");
    // The sphere's umbra on the ground is an ellipse centred where the ray
    // through its centre along −ω meets the ground: x = −0.1 m.
    assert!(dark > 300, "{dark}");
    assert!((mean_x + 0.1).abs() < 0.03, "{mean_x}");
    // Straight under the light side stays unshadowed.
    let (px, _) = project_px(&stage, DVec3::new(0.2, 0.0, 0.0));
    assert!(img[px][3] == 0.0 && img[px][0] == 1.0, "{:?}", img[px]);
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
    println!(
        "object: lit side {:.3}, far side {:.3}",
        mean(&lit_obj),
        mean(&unlit_obj)
    );
    assert!(mean(&lit_obj) > 2.0 * mean(&unlit_obj));
}

fn project_px(stage: &Stage, p: DVec3) -> (usize, glam::DVec2) {
    let q = stage.cam.project(stage.cam_from_world(p)).unwrap();
    let k = q.y.round() as usize * stage.cam.width as usize + q.x.round() as usize;
    (k, q)
}

/// A square plate of side `side`, horizontal (normal +Y), centred on the origin.
fn plate(side: f32) -> Mesh {
    let a = side / 2.0;
    Mesh {
        positions: vec![[-a, 0.0, -a], [a, 0.0, -a], [a, 0.0, a], [-a, 0.0, a]],
        normals: vec![[0.0, 1.0, 0.0]; 4],
        uvs: Vec::new(),
        indices: vec![0, 1, 2, 0, 2, 3],
        albedo_texture: None,
    }
}

#[test]
fn the_penumbra_matches_the_analytic_disc_light_past_an_edge() {
    let gpu = Gpu::headless().expect("a Vulkan adapter (lavapipe)");
    let stage = Stage::new();
    let board = plate(0.4);
    let h = 0.2;
    let obj = stage.object(&board, DVec3::new(0.0, h, 0.0));
    for alpha_deg in [2.0f64, 6.0] {
        let alpha = alpha_deg.to_radians();
        let l = light(DVec3::Y, alpha);
        let img = render(&stage, &gpu, std::slice::from_ref(&obj), &l, 1.0);
        let big_r = h * alpha.tan();
        let w = stage.cam.width as usize;
        // Pixels on the ground near the plate's +x edge (x = 0.2), |z| < 0.1.
        let (mut worst, mut n, mut width_px) = (0.0f64, 0, 0);
        for (k, p) in img.iter().enumerate() {
            let g = stage.ground_at(k % w, k / w);
            if p[3] != 0.0 || g.z.abs() > 0.1 || (g.x - 0.2).abs() > 2.0 * big_r {
                continue;
            }
            let s = ((g.x - 0.2) / big_r).clamp(-1.0, 1.0);
            let want = 1.0 - (s.acos() - s * (1.0 - s * s).sqrt()) / PI;
            worst = worst.max((p[0] as f64 - want).abs());
            n += 1;
            if p[0] > 0.05 && p[0] < 0.95 {
                width_px += 1;
            }
        }
        println!(
            "penumbra α = {alpha_deg}°: R = {:.1} mm, {n} px compared, {width_px} in penumbra, worst |V − analytic| {worst:.3}",
            big_r * 1e3
        );
        assert!(n > 50, "{n}");
        assert!(worst < 0.08, "α {alpha_deg}°: worst {worst}");
    }
}

#[test]
fn extreme_lights_stay_finite_and_never_brighten_the_video() {
    let gpu = Gpu::headless().expect("a Vulkan adapter (lavapipe)");
    let stage = Stage::new();
    let sphere = Mesh::sphere(0.1, 16, 32);
    let obj = stage.object(&sphere, DVec3::new(0.0, 0.1, 0.0));
    let sun = Light {
        // A sun behind ND 3.0 scale: 5e7 over 6.8e-5 sr.
        irradiance: [5e7 * 6.8e-5; 3],
        solid_angle: 6.8e-5,
        ..light(DVec3::new(0.3, 1.0, 0.2), 0.0)
    };
    let cases = [
        ("a sun", sun),
        ("a light at the horizon", light(DVec3::X, 0.05)),
        ("a light below the ground", light(DVec3::new(0.0, -1.0, 0.2), 0.05)),
        ("a hemisphere-sized light", light(DVec3::Y, PI / 2.0)),
        ("a point light", light(DVec3::new(-1.0, 2.0, 0.0), 0.0)),
    ];
    for (what, l) in cases {
        let img = render(&stage, &gpu, std::slice::from_ref(&obj), &l, 0.5);
        let bg: Vec<f32> = img.iter().filter(|p| p[3] == 0.0).map(|p| p[0]).collect();
        assert!(bg.iter().all(|v| v.is_finite() && (0.0..=0.5).contains(v)), "{what}");
        let dark = bg.iter().filter(|v| **v < 0.45).count();
        println!("{what}: {dark} darkened pixels");
        if what.contains("horizon") || what.contains("below") {
            assert_eq!(dark, 0, "{what}");
        } else {
            assert!(dark > 50, "{what}: {dark}");
        }
    }
}

#[test]
fn shadows_need_a_valid_catcher() {
    let gpu = Gpu::headless().expect("a Vulkan adapter (lavapipe)");
    let stage = Stage::new();
    let l = light(DVec3::Y, 0.05);
    let mut r = Renderer::new(&gpu, &stage.cam, &diffuse_of(&l)).unwrap();
    let bad = Catcher::plane(DVec3::ZERO, DVec3::new(0.0, 2.0, 0.0));
    assert!(r.set_shadows(&[l], DMat3::IDENTITY, Some(bad)).is_err());
    let no_disc = Catcher {
        radius: 0.0,
        ..stage.catcher()
    };
    assert!(r.set_shadows(&[l], DMat3::IDENTITY, Some(no_disc)).is_err());
    let nan = Light {
        direction: [f64::NAN, 1.0, 0.0],
        ..l
    };
    assert!(r.set_shadows(&[nan], DMat3::IDENTITY, Some(stage.catcher())).is_err());
}
