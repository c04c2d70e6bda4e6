//! `lightprobe prefilter` and `lightprobe lights`.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use lightprobe::illum::budget::{choose, diffuse_from, min_irradiance, reference_diffuse, DEFAULT_BUDGET};
use lightprobe::illum::lights::extract_dominant;
use lightprobe::illum::sh::{clamp_negative, project};
use lightprobe::io::atomic::write_atomic;
use lightprobe::io::exr::read_latlong;
use lightprobe::io::exr_map::write_map_exr;

/// Arguments of `lightprobe prefilter`.
#[derive(Args)]
pub struct PrefilterCmd {
    /// Lat-long environment map (OpenEXR).
    env: PathBuf,
    /// Output folder: sh.json, diffuse.exr, lights.json.
    #[arg(long)]
    out: PathBuf,
    /// Irradiance error budget (nrmse against brute force) for choosing the
    /// SH order and the lights.
    #[arg(long, default_value_t = DEFAULT_BUDGET)]
    budget: f64,
    /// Force this SH order instead of choosing by the budget.
    #[arg(long)]
    order: Option<usize>,
    /// At most this many dominant lights (0: none).
    #[arg(long, default_value_t = 4)]
    max_lights: usize,
    /// A light is brighter than this multiple of the map's mean luminance.
    #[arg(long, default_value_t = 50.0)]
    threshold: f64,
    /// Diffuse map size (width; height is half).
    #[arg(long, default_value_t = 128)]
    size: u32,
    /// Also write the brute-force diffuse map, diffuse_reference.exr (64 × 32).
    #[arg(long)]
    reference: bool,
}

/// Runs `lightprobe prefilter`.
pub fn prefilter(cmd: PrefilterCmd) -> Result<()> {
    let map = read_latlong(&cmd.env)?;
    std::fs::create_dir_all(&cmd.out)?;
    let choice = match cmd.order {
        None => choose(&map, cmd.budget, cmd.max_lights, cmd.threshold),
        Some(order) => {
            let ex = extract_dominant(&map, cmd.max_lights, cmd.threshold);
            let sh = project(&ex.residual, order);
            let e =
                lightprobe::illum::reference::nrmse(&diffuse_from(&sh, &ex.lights, 64, 32), &reference_diffuse(&map));
            lightprobe::illum::budget::Choice {
                sh,
                lights: ex.lights,
                nrmse: e,
                within_budget: e <= cmd.budget,
                tried: vec![],
            }
        }
    };
    let lights_subtracted = !choice.lights.is_empty();
    write_atomic(
        &cmd.out.join("sh.json"),
        serde_json::to_string_pretty(&choice.sh.to_json(lights_subtracted))?.as_bytes(),
    )?;
    write_atomic(
        &cmd.out.join("lights.json"),
        serde_json::to_string_pretty(&serde_json::json!({ "lights": choice.lights }))?.as_bytes(),
    )?;
    let mut diffuse = diffuse_from(&choice.sh, &choice.lights, cmd.size, cmd.size / 2);
    let min_e = min_irradiance(&choice.sh, &choice.lights, 64, 32);
    let clamped = clamp_negative(&mut diffuse);
    write_map_exr(
        &cmd.out.join("diffuse.exr"),
        &diffuse,
        "diffuse: E(n)/pi, lat-long indexed by the normal",
    )?;
    if cmd.reference {
        write_map_exr(
            &cmd.out.join("diffuse_reference.exr"),
            &reference_diffuse(&map),
            "diffuse, brute force: E(n)/pi, lat-long indexed by the normal",
        )?;
    }
    println!(
        "SH order {} with {} light(s) subtracted: irradiance nrmse {:.2}% against brute force (budget {:.2}%{}); \
         lowest irradiance {min_e:.4e}{}",
        choice.sh.order,
        choice.lights.len(),
        choice.nrmse * 100.0,
        cmd.budget * 100.0,
        if choice.within_budget {
            ""
        } else {
            ", NOT met: the best candidate is used"
        },
        if clamped > 0 {
            format!(" ({clamped} negative texels clamped)")
        } else {
            String::new()
        }
    );
    for (n, order, e) in &choice.tried {
        println!("  tried: {n} light(s), order {order}: {:.3}%", e * 100.0);
    }
    println!("wrote {}", cmd.out.display());
    Ok(())
}

/// Arguments of `lightprobe lights`.
#[derive(Args)]
pub struct LightsCmd {
    /// Lat-long environment map (OpenEXR).
    env: PathBuf,
    /// Output lights.json.
    #[arg(long)]
    out: PathBuf,
    /// At most this many lights.
    #[arg(long, default_value_t = 4)]
    max_lights: usize,
    /// A light is brighter than this multiple of the map's mean luminance.
    #[arg(long, default_value_t = 50.0)]
    threshold: f64,
}

/// Runs `lightprobe lights`.
pub fn lights(cmd: LightsCmd) -> Result<()> {
    let map = read_latlong(&cmd.env)?;
    let ex = extract_dominant(&map, cmd.max_lights, cmd.threshold);
    write_atomic(
        &cmd.out,
        serde_json::to_string_pretty(&serde_json::json!({ "lights": ex.lights }))?.as_bytes(),
    )?;
    for l in &ex.lights {
        println!(
            "light at {:?}: irradiance {:?}, {:.3e} sr",
            l.direction, l.irradiance, l.solid_angle
        );
    }
    println!("wrote {} light(s) to {}", ex.lights.len(), cmd.out.display());
    Ok(())
}
