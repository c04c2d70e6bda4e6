//! Writing one lat-long map in every format the renderer and the paper use:
//! `NAME.exr` (lat-long, canonical), `NAME_cube.exr` (horizontal cross,
//! faces in [`super::formats`]' orientation), `NAME_paraboloid.exr` (front
//! +Y | back −Y) and `NAME_sphere.exr` (the paper's sphere map).

use std::path::{Path, PathBuf};

use super::accuracy::{at_normals, figures, Figures, Targets, GRID};
use super::budget::{choose_against, reference_diffuse, Budget, Choice};
use super::formats::{CubeMap, DiscMap, DiscProjection, DualParaboloid};
use super::glossy::glossy_cube;
use super::sh::clamp_negative;
use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::image::Image;
use crate::io::exr_map::write_map_exr;

/// Writes `map` as `dir/NAME{,_cube,_paraboloid,_sphere}.exr` at `size`
/// texels per face / half / disc; returns the paths.
pub fn write_all_formats(
    dir: &Path,
    name: &str,
    map: &LatLongMap,
    size: u32,
    description: &str,
) -> Result<Vec<PathBuf>, Error> {
    let mut out = Vec::new();
    let mut put = |suffix: &str, img: &Image<[f32; 3]>, what: &str| -> Result<(), Error> {
        let p = dir.join(format!("{name}{suffix}.exr"));
        write_map_exr(&p, img, &format!("{description}; {what}"))?;
        out.push(p);
        Ok(())
    };
    put("", map, "lat-long")?;
    // The other formats are filtered from a copy no finer than 8 texels of
    // lat-long width per face texel (box-filtered, so energy is kept): each
    // target texel then averages ≤ 6×6 samples instead of up to 48×48.
    // The copy's box is half a cube texel wide, on a map as smooth as
    // irradiance: less than the bilinear lookups' own blur.
    let factor = map.width / (8 * size).max(1);
    let coarse = (factor >= 2 && map.width.is_multiple_of(factor) && map.height.is_multiple_of(factor))
        .then(|| crate::envmap::downsample(map, factor));
    let map = coarse.as_ref().unwrap_or(map);
    put(
        "_cube",
        &CubeMap::from_latlong(map, size)?.cross(),
        "cube cross: row 1 = -X +Z +X -Z, +Y above +Z",
    )?;
    put(
        "_paraboloid",
        &DualParaboloid::from_latlong(map, size)?.to_image(),
        "dual paraboloid: front +Y | back -Y",
    )?;
    put(
        "_sphere",
        &DiscMap::from_latlong(map, DiscProjection::Sphere, 2 * size)?.to_image(),
        "sphere map (OpenGL convention)",
    )?;
    Ok(out)
}

/// What [`write_illumination`] makes.
#[derive(Clone, Debug)]
pub struct IllumOptions {
    /// Target of the mean-relative RMS irradiance error
    /// ([`super::accuracy`]; default 1%).
    pub budget: f64,
    /// Target of the worst direction's error, relative to its own
    /// irradiance floored at 10% of the mean (default 5%).
    pub budget_worst: f64,
    /// Force this SH order instead of choosing by the budget.
    pub order: Option<usize>,
    /// At most this many dominant lights (0: none).
    pub max_lights: usize,
    /// Light threshold, a multiple of the mean luminance.
    pub threshold: f64,
    /// Phong exponents of the glossy maps.
    pub glossy: Vec<f64>,
    /// Texels per cube face / paraboloid half.
    pub face: u32,
    /// The smallest lat-long width of the diffuse map; the budget may choose
    /// a larger one ([`super::budget::SIZES`]).
    pub size: u32,
    /// Also write the brute-force `diffuse_reference.exr`.
    pub reference: bool,
}

impl Default for IllumOptions {
    fn default() -> Self {
        IllumOptions {
            budget: super::budget::DEFAULT_BUDGET,
            budget_worst: super::budget::DEFAULT_BUDGET_WORST,
            order: None,
            max_lights: 4,
            threshold: 50.0,
            glossy: vec![10.0, 100.0],
            face: 64,
            size: 128,
            reference: false,
        }
    }
}

impl IllumOptions {
    /// The chooser's budget.
    pub fn to_budget(&self) -> Budget {
        Budget {
            targets: Targets {
                rms: self.budget,
                worst: self.budget_worst,
            },
            max_lights: self.max_lights,
            threshold: self.threshold,
            min_size: self.size,
            order: self.order,
        }
    }
}

/// The outcome of [`write_illumination`].
#[derive(Clone, Debug)]
pub struct IllumReport {
    /// The model chosen (with the chooser's estimate).
    pub choice: Choice,
    /// The error of `diffuse.exr` as written, read back from disk and
    /// measured against the brute force (what `sh.json` records).
    pub written: Figures,
    /// Lowest irradiance over the diffuse map's normals before any clamp.
    pub min_irradiance: f64,
    /// Diffuse texels clamped at 0.
    pub clamped: usize,
}

/// Writes `sh.json`, `lights.json`, the diffuse and glossy maps (every
/// format) for the environment `map` into `dir`.
///
/// `diffuse.exr` is written first, read back and measured
/// ([`super::accuracy::figures`] at the 64 × 32 normals, reading it
/// bilinearly as the renderer does, against the brute force); `sh.json`
/// records that measurement under `error`.
pub fn write_illumination(dir: &Path, map: &LatLongMap, o: &IllumOptions) -> Result<IllumReport, Error> {
    let budget = o.to_budget();
    if let Some(p) = budget.targets.problem() {
        return Err(Error::invalid("the error budget", p));
    }
    if !(8..=8192).contains(&o.size) || !o.size.is_multiple_of(2) {
        return Err(Error::invalid(
            "the diffuse map size",
            format!("--size {} must be even and within 8..=8192 (e.g. 128)", o.size),
        ));
    }
    if map.width < 2 || map.height < 1 || map.pixels.len() != (map.width * map.height) as usize {
        return Err(Error::invalid(
            "the environment map",
            format!(
                "a {}×{} lat-long map holding {} texels cannot be prefiltered",
                map.width,
                map.height,
                map.pixels.len()
            ),
        ));
    }
    if let Some(k) = map.pixels.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(Error::invalid(
            "the environment map",
            format!(
                "texel {k} is {:?}; replace non-finite texels (e.g. by their neighbours) before prefiltering",
                map.pixels[k]
            ),
        ));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create output folder", dir, e))?;
    // The brute-force reference, computed once: for the choice, the
    // measurement of the written file, and `diffuse_reference.exr`.
    let truth = reference_diffuse(map);
    let choice = choose_against(map, &truth, &budget);
    let mut diffuse = choice.diffuse(choice.size, choice.size / 2);
    let min_e = diffuse
        .pixels
        .iter()
        .flatten()
        .fold(f64::INFINITY, |m, v| m.min(*v as f64))
        * std::f64::consts::PI;
    let clamped = clamp_negative(&mut diffuse);
    write_all_formats(
        dir,
        "diffuse",
        &diffuse,
        o.face,
        "diffuse: E(n)/pi, indexed by the normal",
    )?;
    let back = crate::io::exr::read_latlong(&dir.join("diffuse.exr"))?;
    let written = figures(&at_normals(&back, GRID.0, GRID.1), &truth);
    let within = budget.targets.met(&written);
    if !within {
        tracing::warn!(
            rms = written.rms_over_mean,
            worst = written.worst,
            "diffuse.exr misses the error budget"
        );
    }
    let json = |v: serde_json::Value| serde_json::to_string_pretty(&v).unwrap_or_default();
    crate::io::atomic::write_atomic(
        &dir.join("sh.json"),
        json({
            let mut v = choice.sh.to_json(!choice.lights.is_empty());
            // Which model the scene uses: these SH (with lights.json), or the
            // directly filtered diffuse maps (the SH are then the best tried).
            v["model"] = serde_json::json!(if choice.direct.is_some() { "direct" } else { "sh" });
            v["model_description"] = serde_json::json!(choice.describe());
            v["diffuse_size"] = serde_json::json!([choice.size, choice.size / 2]);
            // Older readers: now the mean-relative RMS of the file written.
            v["estimated_nrmse"] = serde_json::json!(written.rms_over_mean);
            v["error"] = serde_json::json!({
                "measured_on": "diffuse.exr as written, read back bilinearly at the 64x32 normals, against the brute-force irradiance",
                "rms_over_mean": written.rms_over_mean,
                "worst_direction": written.worst,
                "worst_normal": written.worst_normal,
                "worst_floor": super::accuracy::FLOOR,
                "target_rms_over_mean": budget.targets.rms,
                "target_worst_direction": budget.targets.worst,
                "within_budget": within,
                "chooser_estimate": {
                    "rms_over_mean": choice.figures.rms_over_mean,
                    "worst_direction": choice.figures.worst,
                },
            });
            v
        })
        .as_bytes(),
    )?;
    crate::io::atomic::write_atomic(
        &dir.join("lights.json"),
        json(serde_json::json!({ "lights": choice.lights })).as_bytes(),
    )?;
    if !o.glossy.is_empty() {
        let cube = CubeMap::from_latlong(map, (4 * o.face).min(512))?;
        for s in &o.glossy {
            let g = glossy_cube(&cube, *s, o.face)?;
            let ll = g.to_latlong(o.size.max(2 * o.face))?;
            let what = format!(
                "glossy: radiance convolved with the normalised Phong lobe s = {s}, indexed by the reflection direction"
            );
            write_all_formats(dir, &format!("glossy_s{s}"), &ll, o.face, &what)?;
        }
    }
    if o.reference {
        write_map_exr(
            &dir.join("diffuse_reference.exr"),
            &truth,
            "diffuse, brute force: E(n)/pi, lat-long indexed by the normal",
        )?;
    }
    Ok(IllumReport {
        choice,
        written,
        min_irradiance: min_e,
        clamped,
    })
}
