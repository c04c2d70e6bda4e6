//! Real spherical harmonics of any order, with +Y as the polar axis
//! (DESIGN.md): the standard z-polar real SH of Sloan, *Stupid Spherical
//! Harmonics Tricks* (2008), without the Condon–Shortley phase, evaluated at
//! (x_s, y_s, z_s) = (z, x, y) of the world direction. So cos θ = y and
//! φ = atan2(x, z):
//! - m = 0: Y_l0 = P̄_l^0(cos θ);
//! - m > 0: Y_lm = √2 P̄_l^m(cos θ) cos(mφ);
//! - m < 0: Y_lm = √2 P̄_l^|m|(cos θ) sin(|m|φ),
//!
//! where P̄_l^m = K_l^m P_l^m are the associated Legendre functions
//! normalised so that the Y_lm are orthonormal, computed by the stable
//! normalised recurrences (Holmes & Featherstone 2002, eqs. 11–13):
//! P̄_0^0 = 1/√(4π), P̄_m^m = √((2m+1)/(2m))·sin θ·P̄_{m−1}^{m−1},
//! P̄_{m+1}^m = √(2m+3)·cos θ·P̄_m^m,
//! P̄_l^m = a_lm (cos θ·P̄_{l−1}^m − b_lm P̄_{l−2}^m),
//! a_lm = √((4l²−1)/(l²−m²)), b_lm = √(((l−1)²−m²)/(4(l−1)²−1)).
//! They stay finite to any order used here (L ≤ 64 is tested).
//! Coefficient (l, m) is at index l² + l + m.
//!
//! **Irradiance** (Ramamoorthi & Hanrahan 2001): E_lm = Â_l L_lm with
//! Â_0 = π, Â_1 = 2π/3, Â_l = 0 for odd l > 1 and, for even l,
//! Â_l = 2π (−1)^(l/2−1) / ((l+2)(l−1)) · l! / (2^l ((l/2)!)²).
//!
//! **Projection** of a lat-long map: L_lm = Σ_texels L(ω) Y_lm(ω) Δω. In
//! DESIGN.md's lat-long convention a row has one θ and φ = 2π(1 − u) is
//! linear in the column, so the sum factorises: per row, the Fourier sums
//! Σ_i L_ij cos(mφ_i) and sin(mφ_i); then Σ_j P̄_l^m(θ_j) Δω_j times those.
//! That is O(W·H·(L+1) + H·(L+1)²) instead of O(W·H·(L+1)²). Each texel is
//! taken as constant over its area and the basis integrated over it
//! exactly: in φ by the factor sinc(mΔφ/2) on the column-centre trig terms,
//! in cos θ by Gauss–Legendre quadrature within the row (L/2 + 4 nodes). So a
//! uniform map projects to L_00 alone, to rounding. The rows come from the
//! map's walk ([`crate::envmap::Texels::par_reduce_rows`]): each row's share
//! is computed in parallel and the shares are added top to bottom, so the
//! coefficients do not depend on the number of threads.

use std::f64::consts::{PI, TAU};

use glam::DVec3;

use crate::envmap::{LatLongMap, Row};

/// Number of coefficients of bands 0..=order.
pub fn n_coeffs(order: usize) -> usize {
    (order + 1) * (order + 1)
}

/// Index of (l, m), −l ≤ m ≤ l.
pub fn index(l: usize, m: i64) -> usize {
    ((l * l + l) as i64 + m) as usize
}

/// P̄_l^m(cos θ) for 0 ≤ m ≤ l ≤ order, at [l(l+1)/2 + m].
fn legendre(order: usize, t: f64, out: &mut Vec<f64>) {
    let n = (order + 1) * (order + 2) / 2;
    out.clear();
    out.resize(n, 0.0);
    let s = (1.0 - t * t).max(0.0).sqrt();
    let at = |l: usize, m: usize| l * (l + 1) / 2 + m;
    out[0] = 1.0 / (4.0 * PI).sqrt();
    for m in 1..=order {
        out[at(m, m)] = ((2 * m + 1) as f64 / (2 * m) as f64).sqrt() * s * out[at(m - 1, m - 1)];
    }
    for m in 0..order {
        out[at(m + 1, m)] = ((2 * m + 3) as f64).sqrt() * t * out[at(m, m)];
    }
    for m in 0..=order {
        for l in m + 2..=order {
            let (lf, mf) = (l as f64, m as f64);
            let a = ((4.0 * lf * lf - 1.0) / (lf * lf - mf * mf)).sqrt();
            let b = (((lf - 1.0).powi(2) - mf * mf) / (4.0 * (lf - 1.0).powi(2) - 1.0)).sqrt();
            out[at(l, m)] = a * (t * out[at(l - 1, m)] - b * out[at(l - 2, m)]);
        }
    }
}

/// The basis Y_lm(d), all (order+1)² of them, for a unit world direction.
pub fn eval_basis(order: usize, d: DVec3, out: &mut [f64]) {
    let mut p = Vec::new();
    legendre(order, d.y.clamp(-1.0, 1.0), &mut p);
    let phi = d.x.atan2(d.z);
    for l in 0..=order {
        let base = l * l + l;
        out[base] = p[l * (l + 1) / 2];
        for m in 1..=l {
            let pm = std::f64::consts::SQRT_2 * p[l * (l + 1) / 2 + m];
            let (s, c) = (m as f64 * phi).sin_cos();
            out[base + m] = pm * c;
            out[base - m] = pm * s;
        }
    }
}

/// Â_l of the clamped cosine (see the module docs).
pub fn a_hat(l: usize) -> f64 {
    match l {
        0 => PI,
        1 => TAU / 3.0,
        l if l % 2 == 1 => 0.0,
        l => {
            // r = l! / (2^l ((l/2)!)²) = C(l, l/2)/2^l, built up without overflow.
            let mut r = 1.0;
            for k in 1..=l / 2 {
                let kf = k as f64;
                r *= (2.0 * kf - 1.0) * (2.0 * kf) / (4.0 * kf * kf);
            }
            let sign = if (l / 2 - 1) % 2 == 0 { 1.0 } else { -1.0 };
            TAU * sign / (((l + 2) * (l - 1)) as f64) * r
        }
    }
}

/// SH coefficients of RGB radiance.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShCoeffs {
    /// Highest band L.
    pub order: usize,
    /// (L+1)² RGB coefficients, (l, m) order.
    pub rgb: Vec<[f64; 3]>,
}

impl ShCoeffs {
    /// Radiance reconstructed in direction `d`.
    pub fn radiance(&self, d: DVec3) -> [f64; 3] {
        self.weighted(d, |_| 1.0)
    }

    /// Irradiance E(n) at a surface with unit normal `n`: Σ Â_l L_lm Y_lm(n).
    /// Not clamped: a negative value is the truncation's ringing.
    pub fn irradiance(&self, n: DVec3) -> [f64; 3] {
        self.weighted(n, a_hat)
    }

    fn weighted(&self, d: DVec3, w: impl Fn(usize) -> f64) -> [f64; 3] {
        let mut y = vec![0.0; n_coeffs(self.order)];
        eval_basis(self.order, d, &mut y);
        let mut out = [0.0; 3];
        for l in 0..=self.order {
            let wl = w(l);
            if wl == 0.0 {
                continue;
            }
            for k in l * l..(l + 1) * (l + 1) {
                for c in 0..3 {
                    out[c] += wl * self.rgb[k][c] * y[k];
                }
            }
        }
        out
    }

    /// Irradiance E(n) (as [`Self::irradiance`]) at the texel centres of a
    /// `w × h` lat-long grid of normals, row-major. Separable, as the
    /// projection is: a row has one cos θ and the columns share their
    /// φ, so per row the bands fold into one cosine and one sine
    /// coefficient per m, Σ_l Â_l √2 P̄_l^m(cos θ) L_l,±m, and a texel costs
    /// O(L) with tabulated cos/sin(mφ) instead of O(L²) with its own
    /// Legendre recurrence and trig calls.
    pub fn irradiance_grid(&self, w: u32, h: u32) -> Vec<[f64; 3]> {
        use rayon::prelude::*;
        let (w, h, order) = (w as usize, h as usize, self.order);
        let at = |l: usize, m: usize| l * (l + 1) / 2 + m;
        // cos/sin(mφ) of each column's centre (φ = atan2(x, z), as eval_basis).
        let trig: Vec<(f64, f64)> = (0..w)
            .flat_map(|i| {
                let d = crate::envmap::latlong_uv_to_dir((i as f64 + 0.5) / w as f64, 0.5);
                let phi = d.x.atan2(d.z);
                (0..=order).map(move |m| {
                    let (s, c) = (m as f64 * phi).sin_cos();
                    (c, s)
                })
            })
            .collect();
        let mut out = vec![[0.0f64; 3]; w * h];
        out.par_chunks_mut(w.max(1)).enumerate().for_each(|(j, row)| {
            let t = crate::envmap::latlong_uv_to_dir(0.5, (j as f64 + 0.5) / h as f64).y;
            let mut p = Vec::new();
            legendre(order, t.clamp(-1.0, 1.0), &mut p);
            let (mut cm, mut sm) = (vec![[0.0f64; 3]; order + 1], vec![[0.0f64; 3]; order + 1]);
            for l in 0..=order {
                let a = a_hat(l);
                if a == 0.0 {
                    continue;
                }
                let base = l * l + l;
                for c in 0..3 {
                    cm[0][c] += a * p[at(l, 0)] * self.rgb[base][c];
                }
                for m in 1..=l {
                    let k = a * std::f64::consts::SQRT_2 * p[at(l, m)];
                    for c in 0..3 {
                        cm[m][c] += k * self.rgb[base + m][c];
                        sm[m][c] += k * self.rgb[base - m][c];
                    }
                }
            }
            for (i, e) in row.iter_mut().enumerate() {
                let tr = &trig[i * (order + 1)..(i + 1) * (order + 1)];
                let mut v = cm[0];
                for m in 1..=order {
                    let (co, si) = tr[m];
                    for c in 0..3 {
                        v[c] += cm[m][c] * co + sm[m][c] * si;
                    }
                }
                *e = v;
            }
        });
        out
    }

    /// The first bands, up to `order` (≤ this one's): the projection of
    /// each coefficient does not depend on the others, so this is the
    /// projection at `order` — but for the row averages of the Legendre
    /// functions, which the higher order integrates with more nodes.
    pub fn truncated(&self, order: usize) -> ShCoeffs {
        let order = order.min(self.order);
        ShCoeffs {
            order,
            rgb: self.rgb[..n_coeffs(order)].to_vec(),
        }
    }

    /// `sh.json` (DESIGN.md): order, basis, radiance coefficients, and
    /// whether the lights of `lights.json` were subtracted first.
    pub fn to_json(&self, lights_subtracted: bool) -> serde_json::Value {
        serde_json::json!({
            "order": self.order,
            "basis": "real-orthonormal-y-polar",
            "coefficients": self.rgb,
            "lights_subtracted": lights_subtracted,
        })
    }
}

/// Gauss–Legendre nodes and weights on [−1, 1] (Newton on P_n; Golub &
/// Welsch give the same to rounding).
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|k| {
            let mut x = (PI * (k as f64 + 0.75) / (n as f64 + 0.5)).cos();
            let mut dp = 1.0;
            for _ in 0..100 {
                let (mut p0, mut p1) = (1.0, x);
                for j in 2..=n {
                    let p2 = ((2 * j - 1) as f64 * x * p1 - (j - 1) as f64 * p0) / j as f64;
                    p0 = p1;
                    p1 = p2;
                }
                let pn = if n == 0 { 1.0 } else { p1 };
                let pn1 = if n == 1 { 1.0 } else { p0 };
                dp = n as f64 * (x * pn - pn1) / (x * x - 1.0);
                let dx = pn / dp;
                x -= dx;
                if dx.abs() < 1e-15 {
                    break;
                }
            }
            (x, 2.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect()
}

/// Projects a lat-long map onto bands 0..=order (see the module docs).
pub fn project(map: &LatLongMap, order: usize) -> ShCoeffs {
    let (w, h) = (map.width as usize, map.height as usize);
    // φ_i = atan2(x, z) at column centres: with u = (i + ½)/W, φ = π − 2π(u − ½) = 2π(1 − u).
    // The texel-area average of cos/sin(mφ) is sinc(mΔφ/2) times the centre value.
    let dphi = TAU / w as f64;
    let trig: Vec<Vec<(f64, f64)>> = (0..=order)
        .map(|m| {
            let x = m as f64 * dphi / 2.0;
            let sinc = if m == 0 { 1.0 } else { x.sin() / x };
            (0..w)
                .map(|i| {
                    let phi = TAU * (1.0 - (i as f64 + 0.5) / w as f64);
                    let (s, c) = (m as f64 * phi).sin_cos();
                    (s * sinc, c * sinc)
                })
                .collect()
        })
        .collect();
    let nodes = gauss_legendre(order / 2 + 4);
    let per_row = |row: Row<'_>| {
        let (j, domega) = (row.j as usize, row.solid_angle);
        // Row-average of P̄_l^m over cos θ ∈ [cos θ₁, cos θ₀].
        let (t0, t1) = ((j as f64 / h as f64 * PI).cos(), ((j + 1) as f64 / h as f64 * PI).cos());
        let mut p = vec![0.0; (order + 1) * (order + 2) / 2];
        let mut q = Vec::new();
        for &(x, wt) in &nodes {
            legendre(order, 0.5 * (t0 + t1) + 0.5 * (t0 - t1) * x, &mut q);
            for (a, b) in p.iter_mut().zip(&q) {
                *a += 0.5 * wt * b;
            }
        }
        // Fourier sums per m: (Σ L cos mφ, Σ L sin mφ) per channel.
        let mut fc = vec![[0.0f64; 3]; order + 1];
        let mut fs = vec![[0.0f64; 3]; order + 1];
        for m in 0..=order {
            let t = &trig[m];
            let (mut c0, mut s0) = ([0.0f64; 3], [0.0f64; 3]);
            for (texel, &(s, c)) in row.iter().zip(t) {
                let v = texel.value.map(f64::from);
                for ch in 0..3 {
                    c0[ch] += v[ch] * c;
                    s0[ch] += v[ch] * s;
                }
            }
            fc[m] = c0;
            fs[m] = s0;
        }
        let mut out = vec![[0.0f64; 3]; n_coeffs(order)];
        for l in 0..=order {
            let base = l * l + l;
            for m in 0..=l {
                let pl = p[l * (l + 1) / 2 + m] * domega;
                for ch in 0..3 {
                    if m == 0 {
                        out[base][ch] += pl * fc[0][ch];
                    } else {
                        let k = std::f64::consts::SQRT_2 * pl;
                        out[base + m][ch] += k * fc[m][ch];
                        out[base - m][ch] += k * fs[m][ch];
                    }
                }
            }
        }
        out
    };
    let rgb = map
        .texels()
        .par_reduce_rows(per_row, vec![[0.0f64; 3]; n_coeffs(order)], |mut rgb, r| {
            for (a, b) in rgb.iter_mut().zip(r) {
                for c in 0..3 {
                    a[c] += b[c];
                }
            }
            rgb
        });
    ShCoeffs { order, rgb }
}

/// The diffuse map (DESIGN.md): a `width × height` lat-long map indexed by
/// the normal, each texel E(n)/π, from SH. Unclamped, so tests can see
/// ringing; [`clamp_negative`] is the last step before writing.
pub fn diffuse_map(sh: &ShCoeffs, width: u32, height: u32) -> LatLongMap {
    LatLongMap::from_texels(width, height, |normal| {
        let e = sh.irradiance(normal.dir);
        [(e[0] / PI) as f32, (e[1] / PI) as f32, (e[2] / PI) as f32]
    })
}

/// Clamps negative texels to 0 and returns how many there were.
pub fn clamp_negative(map: &mut LatLongMap) -> usize {
    let mut n = 0;
    for p in &mut map.pixels {
        if p.iter().any(|v| *v < 0.0) {
            n += 1;
        }
        for v in p.iter_mut() {
            *v = v.max(0.0);
        }
    }
    n
}

#[cfg(test)]
mod tests;
