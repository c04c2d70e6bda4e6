//! Several probes over the objects' workspace (the paper measured probes at
//! several positions): each capture is tagged with its ball's position in
//! the probe frame (world or marker, `manifest.json`'s `probe.position_m`),
//! and each object is lit by the nearest probe or by a blend of the two
//! nearest.
//!
//! Blend: with distances d_a ≤ d_b to the two nearest probes, the weights
//! are w_a = d_b/(d_a + d_b), w_b = d_a/(d_a + d_b) — linear interpolation
//! along the segment between them, w_a = 1 at probe a. Maps are blended per
//! texel (irradiance is linear in radiance, so a blend of irradiance maps is
//! the irradiance of the blended radiance); maps of different sizes are
//! resampled to the first one's by bilinear lookup.

use std::path::Path;

use glam::DVec3;

use crate::envmap::{latlong_uv_to_dir, texel_center_uv, LatLongMap};
use crate::error::Error;
use crate::manifest::Manifest;

/// One probe: where it was and its maps.
#[derive(Clone, Debug)]
pub struct Probe {
    /// A short name (the capture folder's).
    pub name: String,
    /// The ball's centre in the probe frame, metres.
    pub position: DVec3,
    /// E(n)/π by world normal.
    pub diffuse: LatLongMap,
    /// The glossy map, if one was asked for.
    pub glossy: Option<LatLongMap>,
    /// Whether `glossy` is a dual paraboloid (front | back) rather than
    /// lat-long.
    pub glossy_paraboloid: bool,
}

impl Probe {
    /// Loads a capture folder's probe: its position, `diffuse.exr` and, with
    /// `glossy_exponent`, `glossy_s<EXP>.exr` (or, `paraboloid`,
    /// `glossy_s<EXP>_paraboloid.exr`).
    pub fn load(dir: &Path, glossy_exponent: Option<f64>, paraboloid: bool) -> Result<Probe, Error> {
        let m = Manifest::read(&dir.join("manifest.json"))?;
        let suffix = if paraboloid { "_paraboloid" } else { "" };
        let glossy = match glossy_exponent {
            Some(s) => Some(crate::io::exr::read_latlong(
                &dir.join(format!("glossy_s{s}{suffix}.exr")),
            )?),
            None => None,
        };
        Ok(Probe {
            name: dir
                .file_name()
                .map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned()),
            position: DVec3::from_array(m.probe.position_m),
            diffuse: crate::io::exr::read_latlong(&dir.join("diffuse.exr"))?,
            glossy,
            glossy_paraboloid: paraboloid,
        })
    }
}

/// How an object picks its probe.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProbeMode {
    /// The nearest probe.
    Nearest,
    /// The two nearest, weighted by distance.
    Blend,
}

/// The probes an object is lit by: indices and weights (summing to 1).
#[derive(Clone, Debug, PartialEq)]
pub struct Choice {
    /// (probe index, weight), the nearest first.
    pub weights: Vec<(usize, f64)>,
}

/// The probes' positions, and a choice for any point.
#[derive(Clone, Debug)]
pub struct ProbeSet {
    /// The probes.
    pub probes: Vec<Probe>,
    /// How objects choose.
    pub mode: ProbeMode,
}

impl ProbeSet {
    /// A set of at least one probe, whose maps are all finite.
    pub fn new(probes: Vec<Probe>, mode: ProbeMode) -> Result<ProbeSet, Error> {
        if probes.is_empty() {
            return Err(Error::invalid("the probes", "none given: give at least one capture"));
        }
        for p in &probes {
            if !p.position.is_finite() {
                return Err(Error::bad_input(&p.name, "the probe's position is not finite"));
            }
            // Paraboloids blend texel by texel only on one grid (blending
            // resamples other sizes as lat-long).
            let size = |q: &Probe| q.glossy.as_ref().map(|g| (g.width, g.height));
            if (p.glossy_paraboloid || probes[0].glossy_paraboloid) && size(p) != size(&probes[0]) {
                return Err(Error::bad_input(
                    &p.name,
                    "dual-paraboloid glossy maps of several probes must all be the same size",
                ));
            }
        }
        Ok(ProbeSet { probes, mode })
    }

    /// Adds a new capture's probe; one within 1 cm of an existing probe
    /// replaces it (the same spot captured again). Returns its index.
    pub fn add(&mut self, probe: Probe) -> Result<usize, Error> {
        if !probe.position.is_finite() {
            return Err(Error::bad_input(&probe.name, "the probe's position is not finite"));
        }
        if let Some(k) = self
            .probes
            .iter()
            .position(|p| p.position.distance(probe.position) < 0.01)
        {
            self.probes[k] = probe;
            return Ok(k);
        }
        self.probes.push(probe);
        Ok(self.probes.len() - 1)
    }

    /// The probes that light a point at `at` (probe frame).
    pub fn choose(&self, at: DVec3) -> Choice {
        let mut by: Vec<(usize, f64)> = self
            .probes
            .iter()
            .enumerate()
            .map(|(k, p)| (k, p.position.distance(at)))
            .collect();
        by.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (a, da) = by[0];
        match (self.mode, by.get(1)) {
            (ProbeMode::Blend, Some(&(b, db))) if da + db > 0.0 && da > 0.0 => {
                let wb = da / (da + db);
                Choice {
                    weights: vec![(a, 1.0 - wb), (b, wb)],
                }
            }
            _ => Choice {
                weights: vec![(a, 1.0)],
            },
        }
    }

    /// The blended diffuse and glossy maps of `choice`.
    pub fn maps(&self, choice: &Choice) -> (LatLongMap, Option<LatLongMap>) {
        let pick = |f: &dyn Fn(&Probe) -> Option<&LatLongMap>| -> Option<LatLongMap> {
            let parts: Vec<(&LatLongMap, f64)> = choice
                .weights
                .iter()
                .filter_map(|&(k, w)| f(&self.probes[k]).map(|m| (m, w)))
                .collect();
            (parts.len() == choice.weights.len()).then(|| blend(&parts))
        };
        let diffuse = pick(&|p| Some(&p.diffuse)).unwrap_or_else(|| self.probes[0].diffuse.clone());
        (diffuse, pick(&|p| p.glossy.as_ref()))
    }

    /// "name" or "name 70% + name 30%", for the timing report.
    pub fn describe(&self, choice: &Choice) -> String {
        if let [(k, _)] = choice.weights[..] {
            return self.probes[k].name.clone();
        }
        choice
            .weights
            .iter()
            .map(|&(k, w)| format!("{} {:.0}%", self.probes[k].name, 100.0 * w))
            .collect::<Vec<_>>()
            .join(" + ")
    }
}

/// Σ w·map, on the first map's grid.
pub fn blend(parts: &[(&LatLongMap, f64)]) -> LatLongMap {
    let first = parts[0].0;
    let (w, h) = (first.width, first.height);
    let mut out = LatLongMap::new(w, h, vec![[0.0; 3]; (w * h) as usize]);
    for (map, weight) in parts {
        let same = (map.width, map.height) == (w, h) && map.pixels.len() == out.pixels.len();
        for (k, o) in out.pixels.iter_mut().enumerate() {
            let v = if same {
                map.pixels[k]
            } else {
                let (u, v) = texel_center_uv(k as u32 % w, k as u32 / w, w, h);
                map.sample(latlong_uv_to_dir(u, v))
            };
            for c in 0..3 {
                o[c] += (*weight * v[c] as f64) as f32;
            }
        }
    }
    out
}
