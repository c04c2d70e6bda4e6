//! Tests of the disc-image formats: the dual paraboloid, the angular map and
//! the sphere map (their coordinates, round trips and exact texel solid
//! angles). The conversions between every format are tested with the cube
//! in `formats/tests.rs`, whose helpers these share.

use std::f64::consts::PI;

use super::*;
use crate::illum::formats::tests::random_dir;
use crate::rng::Rng;

#[test]
fn texel_solid_angles_are_exact() {
    for n in [1u32, 5, 64] {
        let p = DualParaboloid {
            size: n,
            front: vec![],
            back: vec![],
        };
        let half: f64 = (0..n * n).map(|k| p.texel_solid_angle(k % n, k / n)).sum();
        assert!((half - 2.0 * PI).abs() < 1e-11, "paraboloid {n}: {half}");
        for proj in [DiscProjection::Angular, DiscProjection::Sphere] {
            let m = DiscMap {
                projection: proj,
                image: Image::filled(n, n, [0.0; 3]),
            };
            let all: f64 = (0..n * n).map(|k| m.texel_solid_angle(k % n, k / n)).sum();
            assert!((all - 4.0 * PI).abs() < 1e-11, "{proj:?} {n}: {all}");
        }
    }
    // A texel cut by the rim against dense midpoint integration of dω/da db.
    let (n, i, j) = (16u32, 13u32, 3u32);
    let dx = 2.0 / n as f64;
    let brute = |jac: &dyn Fn(f64) -> f64| {
        let k = 2000;
        let h = dx / k as f64;
        let mut s = 0.0;
        for y in 0..k {
            for x in 0..k {
                let a = -1.0 + i as f64 * dx + (x as f64 + 0.5) * h;
                let b = -1.0 + j as f64 * dx + (y as f64 + 0.5) * h;
                let r = a.hypot(b);
                if r <= 1.0 {
                    s += jac(r) * h * h;
                }
            }
        }
        s
    };
    let p = DualParaboloid {
        size: n,
        front: vec![],
        back: vec![],
    };
    let exact = p.texel_solid_angle(i, j);
    let approx = brute(&|r| 4.0 / (1.0 + r * r).powi(2));
    assert!(
        exact > 0.0 && (exact - approx).abs() < 1e-4 * exact,
        "{exact} vs {approx}"
    );
    let m = DiscMap {
        projection: DiscProjection::Angular,
        image: Image::filled(n, n, [0.0; 3]),
    };
    let (exact, approx) = (m.texel_solid_angle(i, j), brute(&|r| PI * (PI * r).sin() / r));
    assert!((exact - approx).abs() < 1e-4 * exact, "{exact} vs {approx}");
}

#[test]
fn paraboloid_angular_and_sphere_coordinates() {
    let close = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 1e-12 && (a.1 - b.1).abs() < 1e-12;
    // Paraboloid: front = +Y, oriented like the cube's +Y face (x right, +z down).
    let pb = |d: DVec3| dir_to_paraboloid(d);
    assert!(pb(DVec3::Y).0 && close((pb(DVec3::Y).1, pb(DVec3::Y).2), (0.5, 0.5)));
    assert!(close((pb(DVec3::X).1, pb(DVec3::X).2), (1.0, 0.5)));
    assert!(close((pb(DVec3::Z).1, pb(DVec3::Z).2), (0.5, 1.0)));
    let b = pb(DVec3::new(0.0, -0.6, -0.8));
    assert!(!b.0 && close((b.1, b.2), (0.5, 0.75)), "{b:?}");
    // Angular: −Z centre, +X right at ρ = ½, +Y up.
    let ang = DiscProjection::Angular;
    assert!(close(ang.dir_to_uv(DVec3::NEG_Z), (0.5, 0.5)));
    assert!(close(ang.dir_to_uv(DVec3::X), (0.75, 0.5)));
    assert!(close(ang.dir_to_uv(DVec3::Y), (0.5, 0.25)));
    assert!(close(ang.dir_to_uv(DVec3::Z), (1.0, 0.5)));
    // Sphere (OpenGL): +Z centre, +X right at ρ = sin 45°, +Y up, −Z on the rim.
    let sph = DiscProjection::Sphere;
    let r = 0.5 * std::f64::consts::FRAC_1_SQRT_2;
    assert!(close(sph.dir_to_uv(DVec3::Z), (0.5, 0.5)));
    assert!(close(sph.dir_to_uv(DVec3::X), (0.5 + r, 0.5)));
    assert!(close(sph.dir_to_uv(DVec3::Y), (0.5, 0.5 - r)));
    assert!(close(sph.dir_to_uv(DVec3::NEG_Z), (1.0, 0.5)));
    assert!(sph.uv_to_dir(0.0, 0.0).is_none() && ang.uv_to_dir(0.99, 0.99).is_none());
    let mut rng = Rng::new(3);
    for _ in 0..5000 {
        let d = random_dir(&mut rng);
        let (front, u, v) = dir_to_paraboloid(d);
        assert!((paraboloid_to_dir(front, u, v) - d).length() < 1e-12);
        for p in [ang, sph] {
            let (u, v) = p.dir_to_uv(d);
            let e = (p.uv_to_dir(u, v).unwrap() - d).length();
            assert!(e < 1e-7, "{p:?} {d}: {e}");
        }
    }
}
