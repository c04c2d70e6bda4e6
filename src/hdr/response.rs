//! The camera response: g(z) = ln X for each code z, per channel, where X is
//! the relative exposure (irradiance × time) that produces code z.
//!
//! DESIGN.md's CSV: `code,r,g,b`, one row per code, g relative with g at the
//! middle code equal to 0. A 16-bit curve is stored at full resolution.

use std::path::Path;

use crate::error::Error;

/// A response curve: `log_exposure[c][z]` = g_c(z).
#[derive(Clone, Debug, PartialEq)]
pub struct Response {
    /// Bits per code (8 → 256 entries).
    pub bits: u8,
    /// g per channel.
    pub log_exposure: [Vec<f64>; 3],
}

impl Response {
    /// Number of codes.
    pub fn codes(&self) -> usize {
        1 << self.bits
    }

    /// A linear response (RAW): g(z) = ln(z / z_mid), with g(0) extrapolated
    /// as ln(0.5 / z_mid) so that it stays finite.
    pub fn linear(bits: u8) -> Self {
        let n = 1usize << bits;
        let mid = (n / 2) as f64;
        let t: Vec<f64> = (0..n).map(|z| ((z as f64).max(0.5) / mid).ln()).collect();
        Response {
            bits,
            log_exposure: [t.clone(), t.clone(), t],
        }
    }

    /// From an inverse response x = f⁻¹(y) on [0, 1] (y = z / z_max).
    pub fn from_inverse(bits: u8, inverse: impl Fn(f64) -> f64) -> Self {
        let n = 1usize << bits;
        let max = (n - 1) as f64;
        let floor = inverse(0.5 / max).max(1e-12);
        let t: Vec<f64> = (0..n).map(|z| inverse(z as f64 / max).max(floor).ln()).collect();
        let mut r = Response {
            bits,
            log_exposure: [t.clone(), t.clone(), t],
        };
        r.normalise();
        r
    }

    /// Shifts each channel so that g(z_mid) = 0; returns the shifts (the
    /// "scale" of each channel, as ln).
    pub fn normalise(&mut self) -> [f64; 3] {
        let mid = self.codes() / 2;
        let mut shifts = [0.0; 3];
        for (c, g) in self.log_exposure.iter_mut().enumerate() {
            shifts[c] = g[mid];
            g.iter_mut().for_each(|v| *v -= shifts[c]);
        }
        shifts
    }

    /// Exposure range from code 1 to the code below full scale, in stops,
    /// per channel: log₂ e^(g(n−2) − g(1)).
    pub fn span_stops(&self) -> [f64; 3] {
        let n = self.codes();
        std::array::from_fn(|c| (self.log_exposure[c][n - 2] - self.log_exposure[c][1]) / std::f64::consts::LN_2)
    }

    /// Relative linear exposure of code `z` in channel `c`: exp(g(z)).
    pub fn exposure(&self, c: usize, z: u16) -> f64 {
        self.log_exposure[c][(z as usize).min(self.codes() - 1)].exp()
    }

    /// Writes the CSV (`code,r,g,b`).
    pub fn write_csv(&self, path: &Path) -> Result<(), Error> {
        let mut s = String::from("code,r,g,b\n");
        for z in 0..self.codes() {
            s += &format!(
                "{z},{:.9},{:.9},{:.9}\n",
                self.log_exposure[0][z], self.log_exposure[1][z], self.log_exposure[2][z]
            );
        }
        crate::io::atomic::write_atomic(path, s.as_bytes())
    }

    /// Reads the CSV. The code count must be a power of two (8–16 bits) and
    /// every code present; values must be finite and non-decreasing.
    pub fn read_csv(path: &Path) -> Result<Response, Error> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io("cannot read response", path, e))?;
        let mut rows: Vec<(usize, [f64; 3])> = Vec::new();
        for (lineno, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') || line.starts_with("code") {
                continue;
            }
            let bad = || {
                Error::bad_input(
                    path,
                    format!("line {}: expected `code,r,g,b`, got {line:?}", lineno + 1),
                )
            };
            let f: Vec<&str> = line.split(',').map(str::trim).collect();
            if f.len() != 4 {
                return Err(bad());
            }
            let z: usize = f[0].parse().map_err(|_| bad())?;
            let mut v = [0.0f64; 3];
            for c in 0..3 {
                v[c] = f[c + 1].parse().map_err(|_| bad())?;
                if !v[c].is_finite() {
                    return Err(Error::bad_input(path, format!("line {}: non-finite value", lineno + 1)));
                }
            }
            rows.push((z, v));
        }
        let n = rows.len();
        if !(256..=65536).contains(&n) || !n.is_power_of_two() {
            return Err(Error::bad_input(
                path,
                format!("{n} codes: a response lists 2^bits codes (256 for 8-bit)"),
            ));
        }
        let bits = n.trailing_zeros() as u8;
        let mut log_exposure = [vec![f64::NAN; n], vec![f64::NAN; n], vec![f64::NAN; n]];
        for (z, v) in rows {
            if z >= n {
                return Err(Error::bad_input(path, format!("code {z} out of range for {n} codes")));
            }
            for c in 0..3 {
                log_exposure[c][z] = v[c];
            }
        }
        if log_exposure.iter().any(|g| g.iter().any(|v| v.is_nan())) {
            return Err(Error::bad_input(path, "a code is missing or listed twice"));
        }
        for (c, g) in log_exposure.iter().enumerate() {
            if let Some(z) = g.windows(2).position(|w| w[1] < w[0] - 1e-9) {
                return Err(Error::bad_input(
                    path,
                    format!("channel {c} decreases at code {}: a response is monotone", z + 1),
                ));
            }
        }
        Ok(Response { bits, log_exposure })
    }
}

/// Plots g(z) per channel (ln exposure against code) as a PNG.
pub fn plot(r: &Response, path: &Path) -> Result<(), Error> {
    use crate::plot::{Plot, Scale, Series};
    let colours = [[200, 40, 40], [40, 150, 40], [40, 70, 200]];
    let names = ["R", "G", "B"];
    let series = (0..3)
        .map(|c| {
            Series::new(
                names[c],
                (0..r.codes()).map(|z| (z as f64, r.log_exposure[c][z])).collect(),
                colours[c],
            )
        })
        .collect();
    Plot {
        title: "Camera response g(z) = ln exposure".into(),
        x_label: "code z".into(),
        y_label: "g(z), ln relative exposure".into(),
        x_scale: Scale::Linear,
        y_scale: Scale::Linear,
        series,
        ..Plot::default()
    }
    .write_png(path)
}

/// [`make_monotone`] for a recovered per-bin curve, each bin weighted by how
/// often the samples hit it (+0.1, so an unobserved bin still counts a
/// little); returns how many bins it moved (the reports' `monotone_fixes`).
pub fn make_monotone_by_counts(g: &mut [f64], counts: &[u32]) -> usize {
    make_monotone_counted(g, &counts.iter().map(|&k| k as f64 + 0.1).collect::<Vec<_>>())
}

/// [`make_monotone`], returning how many values it moved.
pub fn make_monotone_counted(g: &mut [f64], w: &[f64]) -> usize {
    let before = g.to_vec();
    make_monotone(g, w);
    before
        .iter()
        .zip(g.iter())
        .filter(|(a, b)| (*a - *b).abs() > 1e-12)
        .count()
}

/// Pool-adjacent-violators: the closest non-decreasing sequence (weighted
/// least squares), so a recovered curve is monotone.
pub fn make_monotone(g: &mut [f64], w: &[f64]) {
    let mut blocks: Vec<(f64, f64, usize)> = Vec::with_capacity(g.len()); // (mean, weight, len)
    for (i, &v) in g.iter().enumerate() {
        blocks.push((v, w[i].max(1e-12), 1));
        while blocks.len() > 1 {
            let n = blocks.len();
            let (b, a) = (blocks[n - 1], blocks[n - 2]);
            if a.0 <= b.0 {
                break;
            }
            let wt = a.1 + b.1;
            blocks[n - 2] = ((a.0 * a.1 + b.0 * b.1) / wt, wt, a.2 + b.2);
            blocks.pop();
        }
    }
    let mut i = 0;
    for (mean, _, len) in blocks {
        for v in &mut g[i..i + len] {
            *v = mean;
        }
        i += len;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trip_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.csv");
        let r = Response::from_inverse(8, |y| y.powf(2.2));
        r.write_csv(&p).unwrap();
        let back = Response::read_csv(&p).unwrap();
        for c in 0..3 {
            for z in 0..256 {
                assert!((back.log_exposure[c][z] - r.log_exposure[c][z]).abs() < 1e-8);
            }
        }
        assert!(r.log_exposure[0][128].abs() < 1e-12, "g(mid) = 0");
        std::fs::write(&p, "code,r,g,b\n0,1,2\n").unwrap();
        assert!(Response::read_csv(&p).unwrap_err().to_string().contains("line 2"));
        std::fs::write(&p, "code,r,g,b\n0,1,2,3\n").unwrap();
        assert!(Response::read_csv(&p).unwrap_err().to_string().contains("1 codes"));
    }

    #[test]
    fn pav_makes_monotone_and_keeps_monotone_input() {
        let mut g = vec![0.0, 1.0, 0.5, 2.0, 1.5, 3.0];
        make_monotone(&mut g, &[1.0; 6]);
        assert!(g.windows(2).all(|w| w[0] <= w[1]), "{g:?}");
        assert_eq!(g, vec![0.0, 0.75, 0.75, 1.75, 1.75, 3.0]);
        let mut h = vec![0.0, 1.0, 2.0];
        make_monotone(&mut h, &[1.0; 3]);
        assert_eq!(h, vec![0.0, 1.0, 2.0]);
    }
}
