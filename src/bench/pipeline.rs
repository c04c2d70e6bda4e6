//! The whole chain's speed against its accuracy: default simulated captures
//! (the built-in configs/sim.toml) at two resolutions, with the paper's six
//! stops and with the ND 3.0 stop the sun needs, each timed end to end
//! (bracket, HDR, probe, illumination, preview) and scored against the
//! simulator's truth ([`super::score`]).
//!
//! At the half resolution the simulated lens and the config's measured
//! intrinsics are both scaled by ½ (a binned sensor: f/2, and the pixel
//! centre (c + ½)/2 − ½), so the camera is calibrated as before.

use std::path::Path;
use std::time::Instant;

use super::score::{score_capture, Score};
use crate::capture::{open_camera, run_capture, CaptureOptions};
use crate::config::{Config, NdStop};
use crate::envmap::{Environment, ProceduralSky};
use crate::error::Error;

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

/// Runs the captures into `out` (one folder each).
pub fn run(out: &Path) -> Result<Vec<Row>, Error> {
    let mut rows = Vec::new();
    for half in [true, false] {
        for nd in [false, true] {
            rows.push(one(out, half, nd)?);
        }
    }
    Ok(rows)
}

fn one(out: &Path, half: bool, nd: bool) -> Result<Row, Error> {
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
        },
    )?;
    let wall_s = t.elapsed().as_secs_f64();
    let env = Environment::Procedural(ProceduralSky::default());
    Ok(Row {
        size: (cfg.sim.width, cfg.sim.height),
        nd,
        frames: s.manifest.frames.len(),
        wall_s,
        score: score_capture(&s.dir, &truth, &cfg.sim, &env)?,
    })
}

/// The rows as a Markdown table.
pub fn table(rows: &[Row]) -> String {
    let mut s = String::from("size | stops | frames | wall s | diffuse NRMSE | light ° | circle px | ball mm\n");
    s += "---- | ----- | ------ | ------ | ------------- | ------- | --------- | -------\n";
    let opt = |v: Option<f64>, p: usize| v.map_or("–".into(), |v| format!("{v:.p$}"));
    for r in rows {
        s += &format!(
            "{}×{} | {} | {} | {:.1} | {:.4} | {} | {} | {}\n",
            r.size.0,
            r.size.1,
            if r.nd { "paper + ND 3.0" } else { "paper" },
            r.frames,
            r.wall_s,
            r.score.diffuse_nrmse,
            opt(r.score.light_deg, 2),
            opt(r.score.circle_px, 3),
            opt(r.score.position_mm, 2),
        );
    }
    s
}
