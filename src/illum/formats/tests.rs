use std::f64::consts::PI;

use glam::DVec3;

use super::*;
use crate::envmap::{dir_to_latlong_uv, texel_center_uv};
use crate::rng::Rng;

/// A smooth, strictly positive, coloured environment.
pub(crate) fn smooth_radiance(d: DVec3) -> [f32; 3] {
    [
        1.0 + 0.5 * d.x + 0.3 * d.y * d.y,
        0.8 + 0.4 * d.z + 0.2 * d.x * d.y,
        0.6 + 0.3 * (3.0 * d.x).sin() + 0.2 * d.y,
    ]
    .map(|v| v as f32)
}

/// A W×H lat-long map of [`smooth_radiance`] at texel centres.
pub(crate) fn smooth_map(w: u32, h: u32) -> LatLongMap {
    let data = (0..w * h)
        .map(|k| {
            let (u, v) = texel_center_uv(k % w, k / w, w, h);
            smooth_radiance(latlong_uv_to_dir(u, v))
        })
        .collect();
    LatLongMap::new(w, h, data)
}

/// `sky(d)` plus a uniform disc of radiance `l` and angular radius `radius`
/// around `centre`. Texels near the disc are supersampled 16×16 uniformly
/// in solid angle (u and cos θ stratified), so the disc's energy is exact.
pub(crate) fn disc_map(
    w: u32,
    h: u32,
    centre: DVec3,
    radius: f64,
    l: [f32; 3],
    sky: impl Fn(DVec3) -> [f32; 3],
) -> LatLongMap {
    let c = centre.normalize();
    let diag = ((2.0 * PI / w as f64).powi(2) + (PI / h as f64).powi(2)).sqrt();
    let ss = 16;
    let data = (0..w * h)
        .map(|k| {
            let (i, j) = (k % w, k / w);
            let (u, v) = texel_center_uv(i, j, w, h);
            let d = latlong_uv_to_dir(u, v);
            let base = sky(d);
            if d.dot(c).clamp(-1.0, 1.0).acos() > radius + diag {
                return base;
            }
            let (c0, c1) = ((j as f64 / h as f64 * PI).cos(), ((j + 1) as f64 / h as f64 * PI).cos());
            let mut inside = 0;
            for sy in 0..ss {
                for sx in 0..ss {
                    let uu = (i as f64 + (sx as f64 + 0.5) / ss as f64) / w as f64;
                    let ct = c0 + (c1 - c0) * (sy as f64 + 0.5) / ss as f64;
                    if latlong_uv_to_dir(uu, ct.acos() / PI).dot(c) >= radius.cos() {
                        inside += 1;
                    }
                }
            }
            let f = inside as f32 / (ss * ss) as f32;
            std::array::from_fn(|ch| base[ch] + f * l[ch])
        })
        .collect();
    LatLongMap::new(w, h, data)
}

/// Σ L Ω per channel over texels given as (radiance, direction, Ω).
fn moments(texels: impl Iterator<Item = ([f32; 3], Option<DVec3>, f64)>) -> ([f64; 3], DVec3) {
    let (mut e, mut m) = ([0.0f64; 3], DVec3::ZERO);
    for (l, d, w) in texels {
        for c in 0..3 {
            e[c] += l[c] as f64 * w;
        }
        if let Some(d) = d {
            m += d * (l[0] + l[1] + l[2]) as f64 * w;
        }
    }
    (e, m)
}

/// Energy and energy-weighted mean direction of a lat-long map.
pub(crate) fn latlong_moments(map: &LatLongMap) -> ([f64; 3], DVec3) {
    moments((0..map.width * map.height).map(|k| {
        let (i, j) = (k % map.width, k / map.width);
        let (u, v) = texel_center_uv(i, j, map.width, map.height);
        (
            map.pixels[k as usize],
            Some(latlong_uv_to_dir(u, v)),
            map.texel_solid_angle(j),
        )
    }))
}

/// The same for a cube, its texel directions taken from the Vulkan table
/// ([`vulkan_dir`]), so a face mirrored consistently in both of
/// [`dir_to_cube`] and [`cube_to_dir`] still moves the light.
fn cube_moments(cube: &CubeMap) -> ([f64; 3], DVec3) {
    let n = cube.size;
    moments((0..6 * n * n).map(|k| {
        let (f, i, j) = ((k / (n * n)) as usize, k % n, (k % (n * n)) / n);
        (
            cube.faces[f][(k % (n * n)) as usize],
            Some(vulkan_dir(f, texel_center(n, i), texel_center(n, j))),
            cube.texel_solid_angle(i, j),
        )
    }))
}

fn paraboloid_moments(p: &DualParaboloid) -> ([f64; 3], DVec3) {
    let n = p.size;
    let sa: Vec<f64> = (0..n * n).map(|k| p.texel_solid_angle(k % n, k / n)).collect();
    moments((0..2 * n * n).map(|k| {
        let (front, t) = (k < n * n, k % (n * n));
        let img = if front { &p.front } else { &p.back };
        let (u, v) = texel_center_uv(t % n, t / n, n, n);
        (img[t as usize], Some(paraboloid_to_dir(front, u, v)), sa[t as usize])
    }))
}

fn disc_moments(m: &DiscMap) -> ([f64; 3], DVec3) {
    let n = m.size();
    moments((0..n * n).map(|k| {
        (
            m.pixels[k as usize],
            m.texel_dir(k % n, k / n),
            m.texel_solid_angle(k % n, k / n),
        )
    }))
}

fn rel(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|c| ((a[c] - b[c]) / b[c]).abs()).fold(0.0, f64::max)
}

fn angle_deg(a: DVec3, b: DVec3) -> f64 {
    a.normalize().dot(b.normalize()).clamp(-1.0, 1.0).acos().to_degrees()
}

pub(crate) fn random_dir(rng: &mut Rng) -> DVec3 {
    let z = 2.0 * rng.uniform() - 1.0;
    let phi = 2.0 * PI * rng.uniform();
    let s = (1.0 - z * z).sqrt();
    DVec3::new(s * phi.cos(), s * phi.sin(), z)
}

/// The Vulkan table written out independently: the CTS's compMap/signMap
/// (component index and sign of s_c, t_c, r_c per face).
const COMP: [[usize; 3]; 6] = [[2, 1, 0], [2, 1, 0], [0, 2, 1], [0, 2, 1], [0, 1, 2], [0, 1, 2]];
const SIGN: [[f64; 3]; 6] = [
    [-1., -1., 1.],
    [1., -1., -1.],
    [1., 1., 1.],
    [1., -1., -1.],
    [1., -1., 1.],
    [-1., -1., -1.],
];

fn vulkan_face_coords(d: DVec3) -> (usize, f64, f64) {
    let v = d.to_array();
    let major = (0..3).fold(0, |m, k| if v[k].abs() > v[m].abs() { k } else { m });
    let face = 2 * major + usize::from(v[major] < 0.0);
    let c = |n: usize| SIGN[face][n] * v[COMP[face][n]];
    (face, c(0) / c(2), c(1) / c(2))
}

/// The direction the table sends to (s, t) on `face` (its inverse, with
/// r_c = 1), independent of [`cube_to_dir`].
fn vulkan_dir(face: usize, s: f64, t: f64) -> DVec3 {
    let mut v = [0.0; 3];
    for (n, x) in [s, t, 1.0].into_iter().enumerate() {
        v[COMP[face][n]] = SIGN[face][n] * x;
    }
    DVec3::from_array(v).normalize()
}

#[test]
fn cube_faces_follow_the_vulkan_table() {
    let mut rng = Rng::new(7);
    for _ in 0..2000 {
        let d = random_dir(&mut rng);
        let (f, s, t) = dir_to_cube(d);
        let (g, s2, t2) = vulkan_face_coords(d);
        assert_eq!(f, g, "{d}");
        assert!(
            (s - s2).abs() < 1e-12 && (t - t2).abs() < 1e-12,
            "{d}: {s},{t} vs {s2},{t2}"
        );
    }
    // The brief's table, spelled out: (1, −t, −s), (−1, −t, s), (s, 1, t), ...
    let (s, t) = (0.3, -0.6);
    let expect = [
        DVec3::new(1.0, -t, -s),
        DVec3::new(-1.0, -t, s),
        DVec3::new(s, 1.0, t),
        DVec3::new(s, -1.0, -t),
        DVec3::new(s, -t, 1.0),
        DVec3::new(-s, -t, -1.0),
    ];
    for (f, e) in expect.iter().enumerate() {
        assert!(
            (cube_to_dir(f, s, t) - e.normalize()).length() < 1e-15,
            "face {}",
            FACE_NAMES[f]
        );
    }
    assert_eq!(dir_to_cube(DVec3::ZERO), (0, 0.0, 0.0));
    assert_eq!(dir_to_cube(DVec3::NAN).0, 0);
}

#[test]
fn cube_round_trips_to_1e12() {
    let mut rng = Rng::new(11);
    let mut worst: f64 = 0.0;
    for _ in 0..20000 {
        let d = random_dir(&mut rng);
        let (f, s, t) = dir_to_cube(d);
        assert!(s.abs() <= 1.0 && t.abs() <= 1.0);
        worst = worst.max((cube_to_dir(f, s, t) - d).length());
        let (s, t) = (2.0 * rng.uniform() - 1.0, 2.0 * rng.uniform() - 1.0);
        let (g, s2, t2) = dir_to_cube(cube_to_dir(f, s, t));
        assert_eq!(f, g);
        worst = worst.max((s - s2).abs()).max((t - t2).abs());
    }
    println!("cube round trip: worst error {worst:.2e}");
    assert!(worst < 1e-12);
}

#[test]
fn cross_layout_is_seamless() {
    let n = 16;
    let cube = CubeMap::from_texels(n, |f, i, j| {
        let d = cube_to_dir(f, texel_center(n, i), texel_center(n, j));
        [d.x as f32, d.y as f32, d.z as f32]
    });
    let img = cube.cross();
    assert_eq!((img.width, img.height), (4 * n, 3 * n));
    let at = |x: u32, y: u32| {
        let p = img.pixels[(y * img.width + x) as usize];
        DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    };
    let (mut seams, step) = (0, 2.0 * 2.0 / n as f64);
    for y in 0..3 * n {
        for x in 0..4 * n {
            for (x2, y2) in [(x + 1, y), (x, y + 1)] {
                if x2 >= 4 * n || y2 >= 3 * n || at(x, y) == DVec3::ZERO || at(x2, y2) == DVec3::ZERO {
                    continue;
                }
                let gap = at(x, y).angle_between(at(x2, y2));
                assert!(gap < step, "cross ({x},{y})-({x2},{y2}) jumps {gap} rad");
                seams += usize::from(x / n != x2 / n || y / n != y2 / n);
            }
        }
    }
    assert_eq!(seams, 5 * n as usize, "five shared edges inside the cross");
    assert_eq!(CubeMap::from_cross(&img).unwrap(), cube);
    assert!(CubeMap::from_cross(&LatLongMap::new(8, 5, vec![[0.0; 3]; 40])).is_err());
}

#[test]
fn cube_texel_solid_angles_are_exact() {
    for n in [1u32, 5, 64] {
        let cube: f64 = (0..n * n).map(|k| cube_texel_solid_angle(n, k % n, k / n)).sum();
        assert!((6.0 * cube - 4.0 * PI).abs() < 1e-12, "cube {n}: {cube}");
    }
}

#[test]
fn conversions_keep_energy() {
    let light = DVec3::new(0.4, 0.5, -0.7);
    let maps = [
        ("smooth", smooth_map(256, 128)),
        (
            "disc",
            disc_map(256, 128, light, 3f64.to_radians(), [400.0, 300.0, 200.0], |d| {
                smooth_radiance(d).map(|v| 0.2 * v)
            }),
        ),
    ];
    for (name, map) in &maps {
        let (e0, _) = latlong_moments(map);
        let cube = CubeMap::from_latlong(map, 48).unwrap();
        let (ec, _) = cube_moments(&cube);
        let (ecl, _) = latlong_moments(&cube.to_latlong(256).unwrap());
        let par = DualParaboloid::from_latlong(map, 64).unwrap();
        let (ep, _) = paraboloid_moments(&par);
        let (epl, _) = latlong_moments(&par.to_latlong(256).unwrap());
        let (ea, _) = disc_moments(&DiscMap::from_latlong(map, DiscProjection::Angular, 128).unwrap());
        let (es, _) = disc_moments(&DiscMap::from_latlong(map, DiscProjection::Sphere, 128).unwrap());
        let r = [
            rel(ec, e0),
            rel(ecl, e0),
            rel(ep, e0),
            rel(epl, e0),
            rel(ea, e0),
            rel(es, e0),
        ];
        println!(
            "energy {name}: cube {:.2e}, cube→ll {:.2e}, parab {:.2e}, parab→ll {:.2e}, angular {:.2e}, sphere {:.2e}",
            r[0], r[1], r[2], r[3], r[4], r[5]
        );
        assert!(r[..4].iter().all(|&x| x < 5e-3), "{name}: {r:?}");
    }
}

#[test]
fn a_light_stays_where_it_is_in_every_format() {
    // Off-centre on each face (so a mirrored face would move it), each axis,
    // and the (1, 1, 1) cube corner.
    let mut lights: Vec<DVec3> = (0..6).map(|f| cube_to_dir(f, 0.45, -0.3)).collect();
    lights.extend([
        DVec3::X,
        DVec3::NEG_X,
        DVec3::Y,
        DVec3::NEG_Y,
        DVec3::Z,
        DVec3::NEG_Z,
        DVec3::ONE,
    ]);
    let mut worst = [0.0f64; 7];
    for &c in &lights {
        let c = c.normalize();
        let map = disc_map(256, 128, c, 2f64.to_radians(), [100.0; 3], |_| [0.0; 3]);
        let cube = CubeMap::from_latlong(&map, 32).unwrap();
        let par = DualParaboloid::from_latlong(&map, 64).unwrap();
        let dirs = [
            latlong_moments(&map).1,
            cube_moments(&cube).1,
            latlong_moments(&cube.to_latlong(256).unwrap()).1,
            paraboloid_moments(&par).1,
            latlong_moments(&par.to_latlong(256).unwrap()).1,
            disc_moments(&DiscMap::from_latlong(&map, DiscProjection::Angular, 128).unwrap()).1,
            disc_moments(&DiscMap::from_latlong(&map, DiscProjection::Sphere, 128).unwrap()).1,
        ];
        for (w, d) in worst.iter_mut().zip(dirs) {
            *w = w.max(angle_deg(d, c));
        }
        // The brightest cube texel is on the light's face, within a texel of it.
        let (f, s, t) = dir_to_cube(c);
        let best = (0..6 * 32 * 32).max_by(|&a, &b| {
            let l = |k: usize| cube.faces[k / 1024][k % 1024][0];
            l(a).total_cmp(&l(b))
        });
        let k = best.unwrap();
        let texel = vulkan_dir(
            k / 1024,
            texel_center(32, (k % 32) as u32),
            texel_center(32, (k % 1024 / 32) as u32),
        );
        assert!(
            angle_deg(texel, c) < 2.9,
            "light {c} ({}, {s:.2}, {t:.2}): brightest at {texel}",
            FACE_NAMES[f]
        );
        // And the lat-long map's brightest texel is at the light.
        let (u, v) = dir_to_latlong_uv(c);
        let kmax = (0..map.pixels.len())
            .max_by(|&a, &b| map.pixels[a][0].total_cmp(&map.pixels[b][0]))
            .unwrap() as u32;
        let (du, dv) = (
            ((kmax % 256) as f64 + 0.5) / 256.0 - u,
            ((kmax / 256) as f64 + 0.5) / 128.0 - v,
        );
        assert!(
            dv.abs() < 1.5 / 128.0 && (du.abs() < 1.5 / 256.0 || c.y.abs() > 0.99),
            "{c}: {du} {dv}"
        );
    }
    let names = [
        "lat-long",
        "cube",
        "cube→ll",
        "paraboloid",
        "parab→ll",
        "angular",
        "sphere",
    ];
    for (n, w) in names.iter().zip(worst) {
        println!("light direction, worst over {} lights: {n} {w:.3}°", lights.len());
        assert!(w < 1.0, "{n}: {w}°");
    }
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let map = smooth_map(16, 8);
    assert!(CubeMap::from_latlong(&map, 0).is_err());
    assert!(DualParaboloid::from_latlong(&map, MAX_SIZE + 1).is_err());
    let broken = LatLongMap::new(16, 8, vec![[0.0; 3]; 5]);
    assert!(CubeMap::from_latlong(&broken, 8).is_err());
    assert!(DiscMap::from_latlong(&broken, DiscProjection::Angular, 8).is_err());
    let mut cube = CubeMap::from_latlong(&map, 4).unwrap();
    assert!(cube.to_latlong(1).is_err());
    cube.faces[3].pop();
    assert!(cube.validate().is_err() && cube.to_latlong(16).is_err());
    let _ = cube.sample(DVec3::NEG_Y); // reads 0 for the missing texel, no panic
    assert!(DualParaboloid {
        size: 2,
        front: vec![],
        back: vec![]
    }
    .to_latlong(8)
    .is_err());
}
