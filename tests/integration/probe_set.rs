//! Several probes: the nearest, or a blend of the two nearest, lights each
//! object; a renderer draws objects lit by different probes in one frame.

use glam::{DMat3, DVec3};
use lightprobe::envmap::LatLongMap;
use lightprobe::render::probes::{blend, Probe, ProbeMode, ProbeSet};

fn flat(w: u32, h: u32, level: f32) -> LatLongMap {
    LatLongMap::new(w, h, vec![[level; 3]; (w * h) as usize])
}

fn probe(name: &str, x: f64, level: f32) -> Probe {
    Probe {
        name: name.into(),
        position: DVec3::new(x, 0.0, 0.0),
        diffuse: flat(16, 8, level),
        glossy: None,
        glossy_paraboloid: false,
    }
}

fn set(mode: ProbeMode) -> ProbeSet {
    ProbeSet::new(
        vec![probe("A", 0.0, 1.0), probe("B", 1.0, 3.0), probe("C", 3.0, 9.0)],
        mode,
    )
    .unwrap()
}

#[test]
fn the_nearest_probe_switches_halfway_and_the_blend_is_linear_between_probes() {
    let near = set(ProbeMode::Nearest);
    assert_eq!(near.choose(DVec3::new(0.49, 0.0, 0.0)).weights, vec![(0, 1.0)]);
    assert_eq!(near.choose(DVec3::new(0.51, 0.0, 0.0)).weights, vec![(1, 1.0)]);
    let mix = set(ProbeMode::Blend);
    // At a probe: that probe alone (no division by zero).
    assert_eq!(mix.choose(DVec3::ZERO).weights, vec![(0, 1.0)]);
    for x in [0.1, 0.25, 0.5, 0.9] {
        let c = mix.choose(DVec3::new(x, 0.0, 0.0));
        let (d, _) = mix.maps(&c);
        // Linear between A (1) and B (3) along the segment.
        let want = 1.0 + 2.0 * x as f32;
        assert!(
            (d.pixels[0][0] - want).abs() < 1e-5,
            "x {x}: {} vs {want}",
            d.pixels[0][0]
        );
        let total: f64 = c.weights.iter().map(|w| w.1).sum();
        assert!((total - 1.0).abs() < 1e-12);
    }
    let c = mix.choose(DVec3::new(0.25, 0.0, 0.0));
    assert_eq!(mix.describe(&c), "A 75% + B 25%");
    assert_eq!(near.describe(&near.choose(DVec3::new(2.5, 0.0, 0.0))), "C");
}

#[test]
fn maps_of_different_sizes_blend_on_the_first_grid() {
    let a = flat(16, 8, 2.0);
    let b = flat(64, 32, 4.0);
    let m = blend(&[(&a, 0.5), (&b, 0.5)]);
    assert_eq!((m.width, m.height), (16, 8));
    assert!(m.pixels.iter().all(|p| (p[0] - 3.0).abs() < 1e-5));
}

#[test]
fn a_probe_set_needs_probes_with_finite_positions() {
    assert!(ProbeSet::new(Vec::new(), ProbeMode::Nearest).is_err());
    let mut p = probe("A", 0.0, 1.0);
    p.position.x = f64::NAN;
    assert!(ProbeSet::new(vec![p], ProbeMode::Blend).is_err());
}

#[cfg(feature = "gpu")]
#[test]
fn two_objects_in_one_frame_are_lit_by_their_own_probes() {
    use lightprobe::geom::{CameraModel, Rigid};
    use lightprobe::render::gpu::Gpu;
    use lightprobe::render::mesh::Mesh;
    use lightprobe::render::shade::{Object, Renderer};
    let gpu = Gpu::headless().expect("a Vulkan adapter (lavapipe)");
    let cam = CameraModel::ideal(320, 240, 300.0);
    let mut r = Renderer::new(&gpu, &cam, &flat(16, 8, 1.0)).unwrap();
    r.set_background(&vec![[0.0; 3]; 320 * 240]).unwrap();
    r.set_probe(1, &flat(16, 8, 3.0), None).unwrap();
    assert!(
        r.set_probe(3, &flat(16, 8, 3.0), None).is_err(),
        "slots are added in order"
    );
    let sphere = Mesh::sphere(0.1, 16, 32);
    let at = |x: f64| Rigid {
        rotation: DMat3::IDENTITY,
        translation: DVec3::new(x, 0.0, 1.0),
    };
    let left = Object::new(&sphere, at(-0.2), DMat3::IDENTITY);
    let right = Object {
        probe: 1,
        ..Object::new(&sphere, at(0.2), DMat3::IDENTITY)
    };
    let img = r.render(&[left.clone(), right.clone()]).unwrap();
    let level = |x0: usize, x1: usize| {
        let v: Vec<f32> = img
            .iter()
            .enumerate()
            .filter(|(k, p)| p[3] == 1.0 && (x0..x1).contains(&(k % 320)))
            .map(|(_, p)| p[0])
            .collect();
        assert!(v.len() > 500);
        v.iter().sum::<f32>() / v.len() as f32
    };
    let (l, rr) = (level(0, 160), level(160, 320));
    println!("probe 0 lights the left sphere at {l:.3}, probe 1 the right at {rr:.3}");
    assert!((l - 1.0).abs() < 0.01 && (rr - 3.0).abs() < 0.03, "{l} {rr}");
    let bad = Object { probe: 2, ..right };
    assert!(r.render(&[left, bad]).is_err());
}
