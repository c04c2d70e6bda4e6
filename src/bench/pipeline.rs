//! The whole chain's speed against its accuracy: default simulated captures
//! (the built-in configs/sim.toml) at two resolutions, with the paper's six
//! stops and with the ND 3.0 stop the sun needs, each timed end to end
//! (bracket, HDR, probe, illumination, preview) and scored against the
//! simulator's truth ([`super::score`]). Then the illumination stage alone
//! on the full-size ND capture's `env.exr`, at forced SH orders 1, 2, 4 and
//! 8 (with its dominant lights), each `diffuse.exr` written and scored. Two
//! plots: the captures' wall time against the diffuse error, and the
//! diffuse error against the SH order (the stage's time, which the glossy
//! maps and the brute-force check dominate, is in the table).
//!
//! At the half resolution the simulated lens and the config's measured
//! intrinsics are both scaled by ½ (a binned sensor: f/2, and the pixel
//! centre (c + ½)/2 − ½), so the camera is calibrated as before.

use std::path::Path;
use std::time::Instant;

use super::score::{diffuse_error_in, score_capture, world_from_map, Score};
use crate::capture::{open_camera, run_capture, CaptureOptions};
use crate::config::{Config, NdStop};
use crate::envmap::{Environment, ProceduralSky};
use crate::error::Error;
use crate::illum::outputs::{write_illumination, IllumOptions};
use crate::manifest::Manifest;
use crate::plot::{palette, Plot, Scale, Series};

/// The built-in default config.
const DEFAULT_CONFIG: &str = include_str!("../../configs/sim.toml");

/// One timed, scored capture.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    /// Frame size.
    pub size: (u32, u32),
    /// Whether the ND 3.0 stop was shot.
    pub nd: bool,
    /// Frames kept.
    pub frames: usize,
    /// Wall time of the whole capture, seconds.
    pub wall_s: f64,
    /// The scores.
    pub score: Score,
}

/// The illumination stage at one forced SH order.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ShRow {
    /// SH order.
    pub order: usize,
    /// Wall time of `write_illumination`, seconds.
    pub wall_s: f64,
    /// Diffuse score of the `diffuse.exr` it wrote.
    pub diffuse_nrmse: f64,
}

/// Everything the benchmark measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PipelineBench {
    /// The captures.
    pub rows: Vec<Row>,
    /// The SH sweep on the last (full-size, ND) capture.
    pub sh: Vec<ShRow>,
}

/// SH orders of the sweep.
const SH_ORDERS: [usize; 4] = [1, 2, 4, 8];

/// Runs the captures into `out` (one folder each), the SH sweep, and the
/// plots.
pub fn run(out: &Path) -> Result<PipelineBench, Error> {
    let mut rows = Vec::new();
    let mut last = None;
    for half in [true, false] {
        for nd in [false, true] {
            let (row, dir, truth) = one(out, half, nd)?;
            rows.push(row);
            last = Some((dir, truth));
        }
    }
    let mut sh = Vec::new();
    if let Some((dir, truth)) = last {
        let env_map = crate::io::exr::read_latlong(&dir.join("env.exr"))?;
        let frame = world_from_map(&Manifest::read(&dir.join("manifest.json"))?, &truth);
        let env = Environment::Procedural(ProceduralSky::default());
        for order in SH_ORDERS {
            let to = out.join(format!("sh-order-{order}"));
            let t = Instant::now();
            let o = IllumOptions {
                order: Some(order),
                ..IllumOptions::default()
            };
            write_illumination(&to, &env_map, &o)?;
            let wall_s = t.elapsed().as_secs_f64();
            let diffuse = crate::io::exr::read_latlong(&to.join("diffuse.exr"))?;
            sh.push(ShRow {
                order,
                wall_s,
                diffuse_nrmse: diffuse_error_in(&diffuse, &env, frame),
            });
        }
    }
    let b = PipelineBench { rows, sh };
    plot(&b, out)?;
    Ok(b)
}

fn plot(b: &PipelineBench, dir: &Path) -> Result<(), Error> {
    let captures = |nd: bool| -> Vec<(f64, f64)> {
        b.rows
            .iter()
            .filter(|r| r.nd == nd)
            .map(|r| (r.wall_s, r.score.diffuse_nrmse))
            .collect()
    };
    Plot {
        title: "Whole capture: wall time against diffuse error (640×480, then 1280×960)".into(),
        x_label: "capture wall time, s".into(),
        y_label: "diffuse.exr NRMSE vs brute force".into(),
        x_scale: Scale::Linear,
        y_scale: Scale::Log10,
        series: vec![
            Series::new("paper's six stops", captures(false), palette(0)),
            Series::new("paper + ND 3.0", captures(true), palette(1)),
        ],
        ..Plot::default()
    }
    .write_png(&dir.join("pipeline_captures.png"))?;
    if b.sh.is_empty() {
        return Ok(());
    }
    Plot {
        title: "Illumination stage on the 1280×960 ND capture: the SH order".into(),
        x_label: "SH order (and the dominant lights)".into(),
        y_label: "diffuse.exr NRMSE vs brute force".into(),
        x_scale: Scale::Linear,
        y_scale: Scale::Log10,
        series: vec![Series::new(
            "forced SH order (with dominant lights)",
            b.sh.iter().map(|r| (r.order as f64, r.diffuse_nrmse)).collect(),
            palette(2),
        )],
        ..Plot::default()
    }
    .write_png(&dir.join("pipeline_sh.png"))
}

fn one(out: &Path, half: bool, nd: bool) -> Result<(Row, std::path::PathBuf, crate::camera::sim::SimTruth), Error> {
    let mut cfg = Config::parse(DEFAULT_CONFIG, Path::new("configs/sim.toml (built in)"))?;
    cfg.base_dir = ".".into();
    if half {
        let s = &mut cfg.sim;
        (s.width, s.height) = (s.width / 2, s.height / 2);
        (s.lens.fx, s.lens.fy) = (s.lens.fx / 2.0, s.lens.fy / 2.0);
        if let Some(m) = cfg.probe.intrinsics.as_mut() {
            (m.width, m.height) = (m.width / 2, m.height / 2);
            (m.fx, m.fy) = (m.fx / 2.0, m.fy / 2.0);
            (m.cx, m.cy) = ((m.cx + 0.5) / 2.0 - 0.5, (m.cy + 0.5) / 2.0 - 0.5);
        }
    }
    if nd {
        cfg.bracket.nd_stops = vec![NdStop {
            exposure: "1/200".into(),
            od: 3.0,
        }];
    }
    let dir = out.join(format!(
        "{}x{}{}",
        cfg.sim.width,
        cfg.sim.height,
        if nd { "-nd" } else { "" }
    ));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io("cannot create", &dir, e))?;
    let t = Instant::now();
    let opened = open_camera(&cfg)?;
    let truth = opened
        .truth
        .clone()
        .ok_or_else(|| Error::invalid("bench pipeline", "the built-in config is not simulated"))?;
    let s = run_capture(
        &cfg,
        opened,
        &dir,
        CaptureOptions {
            auto: false,
            cancel: None,
            progress: &mut |_| {},
            label: None,
            position_m: None,
        },
    )?;
    let wall_s = t.elapsed().as_secs_f64();
    let env = Environment::Procedural(ProceduralSky::default());
    let row = Row {
        size: (cfg.sim.width, cfg.sim.height),
        nd,
        frames: s.manifest.frames.len(),
        wall_s,
        score: score_capture(&s.dir, &truth, &cfg.sim, &env)?,
    };
    Ok((row, s.dir, truth))
}

/// The results as Markdown tables.
pub fn table(b: &PipelineBench) -> String {
    let rows = &b.rows;
    let mut s = String::from(
        "size | stops | frames | wall s | diffuse NRMSE | light ° | circle px | ball mm | in marker frame mm\n",
    );
    s += "---- | ----- | ------ | ------ | ------------- | ------- | --------- | ------- | ------------------\n";
    let opt = |v: Option<f64>, p: usize| v.map_or("–".into(), |v| format!("{v:.p$}"));
    for r in rows {
        s += &format!(
            "{}×{} | {} | {} | {:.1} | {:.4} | {} | {} | {} | {}\n",
            r.size.0,
            r.size.1,
            if r.nd { "paper + ND 3.0" } else { "paper" },
            r.frames,
            r.wall_s,
            r.score.diffuse_nrmse,
            opt(r.score.light_deg, 2),
            opt(r.score.circle_px, 3),
            opt(r.score.position_mm, 2),
            opt(r.score.marker_position_mm, 2),
        );
    }
    if !b.sh.is_empty() {
        s += "\nSH order (1280×960 ND capture's env.exr) | write_illumination s | diffuse NRMSE\n";
        s += "---------------------------------------- | -------------------- | -------------\n";
        for r in &b.sh {
            s += &format!("{} | {:.2} | {:.4}\n", r.order, r.wall_s, r.diffuse_nrmse);
        }
    }
    s
}
