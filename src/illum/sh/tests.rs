use super::*;
use crate::illum::reference;

fn uniform(w: u32, h: u32, l: f32) -> LatLongMap {
    LatLongMap::new(w, h, vec![[l, l, l]; (w * h) as usize])
}

#[test]
fn basis_matches_designs_explicit_low_bands() {
    let d = DVec3::new(0.3, -0.5, 0.81).normalize();
    let (x, y, z) = (d.x, d.y, d.z);
    let mut b = vec![0.0; 9];
    eval_basis(2, d, &mut b);
    let want = [
        0.282095,
        0.488603 * x,
        0.488603 * y,
        0.488603 * z,
        1.092548 * z * x,
        1.092548 * x * y,
        0.315392 * (3.0 * y * y - 1.0),
        1.092548 * z * y,
        0.546274 * (z * z - x * x),
    ];
    for (k, (a, w)) in b.iter().zip(want).enumerate() {
        assert!((a - w).abs() < 2e-6, "Y[{k}] = {a}, want {w}");
    }
    assert_eq!(index(2, -2), 4);
    assert_eq!(index(2, 2), 8);
}

#[test]
fn a_hat_matches_the_closed_forms() {
    assert!((a_hat(2) - PI / 4.0).abs() < 1e-15);
    assert!((a_hat(4) + PI / 24.0).abs() < 1e-15);
    assert_eq!(a_hat(3), 0.0);
    // Â_6 = π/64 (Ramamoorthi & Hanrahan 2001, eq. 8 evaluated).
    assert!((a_hat(6) - PI / 64.0).abs() < 1e-15);
}

#[test]
fn basis_is_orthonormal_to_order_8_and_finite_at_64() {
    let order = 8;
    let map = uniform(512, 256, 1.0);
    let n = n_coeffs(order);
    let mut gram = vec![0.0; n * n];
    let mut y = vec![0.0; n];
    for j in 0..map.height {
        let dw = map.texel_solid_angle(j);
        for i in 0..map.width {
            let (u, v) = crate::envmap::texel_center_uv(i, j, map.width, map.height);
            eval_basis(order, crate::envmap::latlong_uv_to_dir(u, v), &mut y);
            for a in 0..n {
                for b in 0..n {
                    gram[a * n + b] += y[a] * y[b] * dw;
                }
            }
        }
    }
    for a in 0..n {
        for b in 0..n {
            let want = if a == b { 1.0 } else { 0.0 };
            assert!(
                (gram[a * n + b] - want).abs() < 2e-3,
                "<Y{a}, Y{b}> = {}",
                gram[a * n + b]
            );
        }
    }
    let mut big = vec![0.0; n_coeffs(64)];
    for t in [-1.0f64, -0.999_999, 0.0, 0.3, 1.0] {
        eval_basis(64, DVec3::new((1.0 - t * t).sqrt(), t, 0.0), &mut big);
        assert!(big.iter().all(|v| v.is_finite() && v.abs() < 10.0), "t = {t}");
    }
}

#[test]
fn white_furnace_gives_pi_l_and_only_l00() {
    let l = 2.5;
    let sh = project(&uniform(256, 128, l), 8);
    assert!((sh.rgb[0][0] - l as f64 * (4.0 * PI).sqrt()).abs() < 1e-9);
    for k in 1..sh.rgb.len() {
        assert!(sh.rgb[k][0].abs() < 1e-9, "coefficient {k} = {}", sh.rgb[k][0]);
    }
    for n in [DVec3::X, DVec3::Y, -DVec3::Z, DVec3::new(1.0, -2.0, 0.5).normalize()] {
        let e = sh.irradiance(n)[1];
        assert!((e - PI * l as f64).abs() < 1e-9, "E({n}) = {e}");
        let b = reference::irradiance(&uniform(256, 128, l), n)[1];
        assert!((b - PI * l as f64).abs() < 1e-3 * PI * l as f64, "brute force {b}");
    }
}

/// A small disc light of radius `r` at `dir` over black, supersampled 4×4.
pub(crate) fn disc_light(w: u32, h: u32, dir: DVec3, r: f64, radiance: f32) -> LatLongMap {
    let mut data = vec![[0f32; 3]; (w * h) as usize];
    let cos_r = r.cos();
    for j in 0..h {
        for i in 0..w {
            let mut hit = 0;
            for s in 0..16 {
                let u = (i as f64 + (s % 4) as f64 / 4.0 + 0.125) / w as f64;
                let v = (j as f64 + (s / 4) as f64 / 4.0 + 0.125) / h as f64;
                if crate::envmap::latlong_uv_to_dir(u, v).dot(dir) > cos_r {
                    hit += 1;
                }
            }
            data[(j * w + i) as usize] = [radiance * hit as f32 / 16.0; 3];
        }
    }
    LatLongMap::new(w, h, data)
}

#[test]
fn a_small_light_gives_its_cosine_lobe() {
    let dir = DVec3::new(0.4, 0.7, -0.3).normalize();
    let r = 2f64.to_radians();
    let map = disc_light(1024, 512, dir, r, 1000.0);
    // Closed form: a disc of solid angle Ω = 2π(1 − cos r) and radiance L,
    // fully above the horizon: E(n) = L Ω (n·ω) exactly for a uniform disc.
    let omega = TAU * (1.0 - r.cos());
    let big = project(&map, 16);
    for n in [dir, DVec3::Y, DVec3::new(1.0, 0.2, 0.0).normalize()] {
        let want = 1000.0 * omega * n.dot(dir).max(0.0);
        let brute = reference::irradiance(&map, n)[0];
        assert!((brute - want).abs() < 0.005 * 1000.0 * omega, "brute {brute} vs {want}");
        let s = big.irradiance(n)[0];
        assert!((s - want).abs() < 0.02 * 1000.0 * omega, "SH16 {s} vs {want} at {n}");
    }
}

#[test]
fn irradiance_grid_matches_the_per_direction_sum() {
    let mut rng = crate::rng::Rng::new(11);
    for order in [0usize, 1, 2, 5, 8, 16] {
        let sh = ShCoeffs {
            order,
            rgb: (0..n_coeffs(order))
                .map(|_| [rng.normal(), rng.normal(), rng.normal()])
                .collect(),
        };
        let (w, h) = (37u32, 18u32);
        let grid = sh.irradiance_grid(w, h);
        let map = LatLongMap::new(w, h, vec![[0.0; 3]; (w * h) as usize]);
        for t in map.texels().par_map(|t| t) {
            let want = sh.irradiance(t.dir);
            for c in 0..3 {
                assert!(
                    (grid[t.k][c] - want[c]).abs() <= 1e-12 * (1.0 + want[c].abs()),
                    "order {order}, texel ({}, {}): {} vs {}",
                    t.i,
                    t.j,
                    grid[t.k][c],
                    want[c]
                );
            }
        }
    }
}
