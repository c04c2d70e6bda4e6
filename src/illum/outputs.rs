//! Writing one lat-long map in every format the renderer and the paper use:
//! `NAME.exr` (lat-long, canonical), `NAME_cube.exr` (horizontal cross,
//! faces in [`super::formats`]' orientation), `NAME_paraboloid.exr` (front
//! +Y | back −Y) and `NAME_sphere.exr` (the paper's sphere map).

use std::path::{Path, PathBuf};

use super::budget::{choose_against, diffuse_from, min_irradiance, reference_diffuse, Choice};
use super::formats::{CubeMap, DiscMap, DiscProjection, DualParaboloid};
use super::glossy::glossy_cube;
use super::sh::{clamp_negative, project};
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
    /// Irradiance error budget (nrmse against brute force).
    pub budget: f64,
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
    /// Lat-long width of the diffuse map.
    pub size: u32,
    /// Also write the brute-force `diffuse_reference.exr`.
    pub reference: bool,
}

impl Default for IllumOptions {
    fn default() -> Self {
        IllumOptions {
            budget: super::budget::DEFAULT_BUDGET,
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

/// The outcome of [`write_illumination`].
#[derive(Clone, Debug)]
pub struct IllumReport {
    /// The model chosen.
    pub choice: Choice,
    /// Lowest irradiance over the normals before any clamp.
    pub min_irradiance: f64,
    /// Diffuse texels clamped at 0.
    pub clamped: usize,
}

/// Writes `sh.json`, `lights.json`, the diffuse and glossy maps (every
/// format) for the environment `map` into `dir`.
pub fn write_illumination(dir: &Path, map: &LatLongMap, o: &IllumOptions) -> Result<IllumReport, Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create output folder", dir, e))?;
    // The brute-force reference, computed once: for the choice or the error
    // report, and for `diffuse_reference.exr`.
    let truth = reference_diffuse(map);
    let choice = match o.order {
        None => choose_against(map, &truth, o.budget, o.max_lights, o.threshold),
        Some(order) => {
            let ex = super::lights::extract_dominant(map, o.max_lights, o.threshold);
            let sh = project(&ex.residual, order);
            let e = super::reference::nrmse(&diffuse_from(&sh, &ex.lights, 64, 32), &truth);
            Choice {
                sh,
                lights: ex.lights,
                direct: None,
                nrmse: e,
                within_budget: e <= o.budget,
                tried: vec![],
            }
        }
    };
    let json = |v: serde_json::Value| serde_json::to_string_pretty(&v).unwrap_or_default();
    crate::io::atomic::write_atomic(
        &dir.join("sh.json"),
        json({
            let mut v = choice.sh.to_json(!choice.lights.is_empty());
            // Which model the scene uses: these SH (with lights.json), or the
            // directly filtered diffuse maps (the SH are then the best tried).
            v["model"] = serde_json::json!(if choice.direct.is_some() { "direct" } else { "sh" });
            v["model_description"] = serde_json::json!(choice.describe());
            v["estimated_nrmse"] = serde_json::json!(choice.nrmse);
            v
        })
        .as_bytes(),
    )?;
    crate::io::atomic::write_atomic(
        &dir.join("lights.json"),
        json(serde_json::json!({ "lights": choice.lights })).as_bytes(),
    )?;
    let mut diffuse = choice.diffuse(o.size, o.size / 2);
    let min_e = match &choice.direct {
        // A cosine-weighted sum of non-negative radiance.
        Some(d) => d.pixels.iter().flatten().fold(f64::INFINITY, |m, v| m.min(*v as f64)) * std::f64::consts::PI,
        None => min_irradiance(&choice.sh, &choice.lights, 64, 32),
    };
    let clamped = clamp_negative(&mut diffuse);
    write_all_formats(
        dir,
        "diffuse",
        &diffuse,
        o.face,
        "diffuse: E(n)/pi, indexed by the normal",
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
        min_irradiance: min_e,
        clamped,
    })
}
