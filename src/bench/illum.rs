//! `lightprobe bench illum`: the illumination stage's speed-against-accuracy
//! trade, on the shared lat-long maps (`tests/data/valid/envmaps/*.exr`,
//! 1024×512):
//! - SH order (1, 2, 4, 8, 16) against irradiance nrmse and projection time;
//! - glossy cube face size (16, 32, 64) × Phong exponent (10, 100) against
//!   nrmse and filtering time;
//! - the time of the brute-force diffuse reference;
//! - `prefilter`'s error budget: per map, the model and diffuse size the
//!   budget chooses, and the two figures of the `diffuse.exr` it writes
//!   (RMS over the mean irradiance, worst direction over its own irradiance
//!   floored at 10% of the mean; [`crate::illum::accuracy`]), recomputed
//!   from the file read back against the full-resolution brute force
//!   ([`reference::diffuse_map`] of the whole map, no box filter), beside
//!   what `sh.json` reports. Those folders are left in `OUT/prefilter/`.
//!
//! Diffuse reference: [`reference::diffuse_map`] on 64×32 normals from the
//! map box-filtered ×8 (128×64). SH error: nrmse of [`sh::diffuse_map`]
//! (unclamped) against it. Glossy reference: [`glossy_latlong_brute`] on a
//! 128×64 grid of reflection directions; the fast path is [`glossy_cube`] on
//! the map resampled to a 256² cube, read back as a 128×64 lat-long map.
//! Times are wall clock on all cores, the median of [`SH_RUNS`] runs (SH) or
//! [`GLOSSY_RUNS`] runs (glossy); the cube resampling is not timed.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::illum::accuracy::{at_normals, figures, Figures, GRID};
use crate::illum::formats::CubeMap;
use crate::illum::glossy::{glossy_cube, glossy_latlong_brute};
use crate::illum::outputs::{write_illumination, IllumOptions};
use crate::illum::{reference, sh};
use crate::plot::{palette, Plot, Scale, Series};

/// SH orders measured.
pub const ORDERS: [usize; 5] = [1, 2, 4, 8, 16];
/// Glossy output face sizes measured.
pub const FACES: [u32; 3] = [16, 32, 64];
/// Phong exponents measured.
pub const EXPONENTS: [f64; 2] = [10.0, 100.0];
/// Runs per SH timing.
pub const SH_RUNS: usize = 5;
/// Runs per glossy timing.
pub const GLOSSY_RUNS: usize = 3;
/// Face size of the cube the glossy fast path filters.
pub const GLOSSY_INPUT_FACE: u32 = 256;

/// One SH order, per map (in [`IllumBench::maps`] order).
#[derive(Clone, Debug, serde::Serialize)]
pub struct ShRow {
    /// Highest band L.
    pub order: usize,
    /// Irradiance nrmse against the brute force, per map.
    pub nrmse: Vec<f64>,
    /// Projection ms (median of [`SH_RUNS`]), per map.
    pub ms: Vec<f64>,
}

/// One glossy setting, per map.
#[derive(Clone, Debug, serde::Serialize)]
pub struct GlossyRow {
    /// Output face size.
    pub face: u32,
    /// Phong exponent.
    pub exponent: f64,
    /// nrmse against [`glossy_latlong_brute`], per map.
    pub nrmse: Vec<f64>,
    /// [`glossy_cube`] ms (median of [`GLOSSY_RUNS`]), per map.
    pub ms: Vec<f64>,
}

/// The measured trade.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct IllumBench {
    /// Map names (file stems).
    pub maps: Vec<String>,
    /// Map sizes (width, height).
    pub sizes: Vec<(u32, u32)>,
    /// SH orders.
    pub sh: Vec<ShRow>,
    /// Glossy settings.
    pub glossy: Vec<GlossyRow>,
    /// Brute-force diffuse reference ms (downsample + 64×32 normals), per map.
    pub brute_ms: Vec<f64>,
    /// Brute-force glossy reference ms (128×64), per map and exponent.
    pub glossy_brute_ms: Vec<[f64; 2]>,
    /// `prefilter`'s budget, per map.
    pub prefilter: Vec<PrefilterRow>,
}

/// `prefilter` (default options, no glossy maps) on one map.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PrefilterRow {
    /// The model chosen.
    pub model: String,
    /// `diffuse.exr` width × height.
    pub size: (u32, u32),
    /// The figures of `diffuse.exr` read back, against the full-resolution
    /// brute force.
    pub file: Figures,
    /// What `sh.json` reports (against the budget's reference).
    pub reported: Figures,
    /// Whether `sh.json` says both targets are met.
    pub within_budget: bool,
    /// `write_illumination` seconds.
    pub wall_s: f64,
}

/// Runs `prefilter` on `map` into `dir` and scores the file it writes.
fn prefilter_row(map: &LatLongMap, dir: &Path) -> Result<PrefilterRow, Error> {
    let o = IllumOptions {
        glossy: vec![],
        ..IllumOptions::default()
    };
    let t = Instant::now();
    let r = write_illumination(dir, map, &o)?;
    let wall_s = t.elapsed().as_secs_f64();
    let back = crate::io::exr::read_latlong(&dir.join("diffuse.exr"))?;
    let truth = reference::diffuse_map(map, GRID.0, GRID.1);
    Ok(PrefilterRow {
        model: r.choice.describe(),
        size: (back.width, back.height),
        file: figures(&at_normals(&back, GRID.0, GRID.1), &truth),
        reported: r.written,
        within_budget: o.to_budget().targets.met(&r.written),
        wall_s,
    })
}

/// The real maps' folder (carried by the repository).
pub fn maps_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/valid/envmaps")
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Median of the timings (NaN for none).
fn median(v: Vec<f64>) -> f64 {
    crate::stats::median(v).unwrap_or(f64::NAN)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Runs `f` `runs` times; the last result and the median ms.
fn timed<T>(runs: usize, mut f: impl FnMut() -> T) -> (T, f64) {
    let mut times = Vec::with_capacity(runs);
    let mut out = None;
    for _ in 0..runs.max(1) {
        let t = Instant::now();
        out = Some(f());
        times.push(ms(t));
    }
    (out.expect("at least one run"), median(times))
}

fn load_maps(dir: &Path) -> Result<Vec<(String, LatLongMap)>, Error> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io("cannot list", dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("exr")))
        .collect();
    paths.sort();
    if paths.is_empty() {
        return Err(Error::bad_input(dir, "no .exr maps"));
    }
    paths
        .into_iter()
        .map(|p| {
            let name = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            Ok((name, crate::io::exr::read_latlong(&p)?))
        })
        .collect()
}

/// Runs the benchmark on the shared maps; writes `illum_sh.png` into `out`.
pub fn run(out: &Path) -> Result<IllumBench, Error> {
    let maps = load_maps(&maps_dir())?;
    let mut b = IllumBench {
        sh: ORDERS
            .iter()
            .map(|&order| ShRow {
                order,
                nrmse: Vec::new(),
                ms: Vec::new(),
            })
            .collect(),
        glossy: FACES
            .iter()
            .flat_map(|&face| {
                EXPONENTS.iter().map(move |&exponent| GlossyRow {
                    face,
                    exponent,
                    nrmse: Vec::new(),
                    ms: Vec::new(),
                })
            })
            .collect(),
        ..IllumBench::default()
    };
    for (name, map) in &maps {
        b.maps.push(name.clone());
        b.sizes.push((map.width, map.height));
        let (truth, t) = timed(1, || reference::diffuse_map(&crate::envmap::downsample(map, 8), 64, 32));
        b.brute_ms.push(t);
        for row in &mut b.sh {
            let (coeffs, t) = timed(SH_RUNS, || sh::project(map, row.order));
            row.nrmse
                .push(reference::nrmse(&sh::diffuse_map(&coeffs, 64, 32), &truth));
            row.ms.push(t);
        }
        let cube = CubeMap::from_latlong(map, GLOSSY_INPUT_FACE)?;
        let mut brute_t = [0.0; 2];
        for (k, &s) in EXPONENTS.iter().enumerate() {
            let (gref, t) = timed(1, || glossy_latlong_brute(map, s, 128));
            let gref = gref?;
            brute_t[k] = t;
            for row in b.glossy.iter_mut().filter(|r| r.exponent == s) {
                let (g, t) = timed(GLOSSY_RUNS, || glossy_cube(&cube, s, row.face));
                row.nrmse.push(reference::nrmse(&g?.to_latlong(128)?, &gref));
                row.ms.push(t);
            }
        }
        b.glossy_brute_ms.push(brute_t);
        b.prefilter.push(prefilter_row(map, &out.join("prefilter").join(name))?);
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io("cannot create", out, e))?;
    plot(&b, out)?;
    Ok(b)
}

fn plot(b: &IllumBench, dir: &Path) -> Result<(), Error> {
    let pts = |f: &dyn Fn(&ShRow) -> f64| b.sh.iter().map(|r| (median(r.ms.clone()), f(r))).collect();
    Plot {
        title: "SH irradiance: projection time against nrmse (orders 1, 2, 4, 8, 16)".into(),
        x_label: "projection ms (median over maps)".into(),
        y_label: "irradiance nrmse vs brute force".into(),
        x_scale: Scale::Log10,
        y_scale: Scale::Log10,
        series: vec![
            Series::new("mean over maps", pts(&|r| mean(&r.nrmse)), palette(0)),
            Series::new(
                "worst map",
                pts(&|r| r.nrmse.iter().copied().fold(0.0, f64::max)),
                palette(1),
            ),
        ],
        ..Plot::default()
    }
    .write_png(&dir.join("illum_sh.png"))
}

fn pct(v: f64) -> String {
    format!("{:.3}%", v * 100.0)
}

fn worst(v: &[f64], maps: &[String]) -> String {
    v.iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or_else(String::new, |(i, e)| format!("{} ({})", pct(*e), maps[i]))
}

/// Formats the tables (Markdown).
pub fn table(b: &IllumBench) -> String {
    let size = b.sizes.first().map_or_else(String::new, |(w, h)| format!("{w}×{h}"));
    let mut s = format!(
        "{} maps ({size}): {}\n\nSH order | coeffs | mean nrmse | worst nrmse | projection ms (median over maps) | max ms\n---|---|---|---|---|---\n",
        b.maps.len(),
        b.maps.join(", ")
    );
    for r in &b.sh {
        s += &format!(
            "{} | {} | {} | {} | {:.2} | {:.2}\n",
            r.order,
            sh::n_coeffs(r.order),
            pct(mean(&r.nrmse)),
            worst(&r.nrmse, &b.maps),
            median(r.ms.clone()),
            r.ms.iter().copied().fold(0.0, f64::max)
        );
    }
    s += "\nmap";
    for r in &b.sh {
        s += &format!(" | L={} nrmse", r.order);
    }
    s += " | SH9 ms\n---";
    s += &"|---".repeat(b.sh.len() + 1);
    s += "\n";
    let sh9 = b.sh.iter().position(|r| r.order == 2);
    for (i, m) in b.maps.iter().enumerate() {
        s += m;
        for r in &b.sh {
            s += &format!(" | {}", pct(r.nrmse[i]));
        }
        s += &sh9.map_or_else(|| " | –".into(), |k| format!(" | {:.2}", b.sh[k].ms[i]));
        s += "\n";
    }
    s += &format!(
        "\nglossy face | exponent | mean nrmse | worst nrmse | glossy_cube ms (median over maps; input {GLOSSY_INPUT_FACE}² cube)\n---|---|---|---|---\n"
    );
    for r in &b.glossy {
        s += &format!(
            "{} | {} | {} | {} | {:.1}\n",
            r.face,
            r.exponent,
            pct(mean(&r.nrmse)),
            worst(&r.nrmse, &b.maps),
            median(r.ms.clone())
        );
    }
    s += "\nbrute force | median ms | max ms\n---|---|---\n";
    s += &format!(
        "diffuse reference (×8 downsample + 64×32 normals) | {:.1} | {:.1}\n",
        median(b.brute_ms.clone()),
        b.brute_ms.iter().copied().fold(0.0, f64::max)
    );
    for (k, e) in EXPONENTS.iter().enumerate() {
        let v: Vec<f64> = b.glossy_brute_ms.iter().map(|t| t[k]).collect();
        s += &format!(
            "glossy_latlong_brute s={e} (128×64) | {:.0} | {:.0}\n",
            median(v.clone()),
            v.iter().copied().fold(0.0, f64::max)
        );
    }
    s += "\nprefilter (default budget: RMS ≤ 1% of the mean, worst direction ≤ 5%), diffuse.exr read back against the full-resolution brute force at 64×32 normals\n\n";
    s += "map | model | RMS / mean | worst direction | sh.json reports | met | s\n---|---|---|---|---|---|---\n";
    for (m, r) in b.maps.iter().zip(&b.prefilter) {
        s += &format!(
            "{m} | {} | {} | {} | {} / {} | {} | {:.2}\n",
            r.model,
            pct(r.file.rms_over_mean),
            pct(r.file.worst),
            pct(r.reported.rms_over_mean),
            pct(r.reported.worst),
            if r.within_budget { "yes" } else { "**no**" },
            r.wall_s
        );
    }
    s
}
