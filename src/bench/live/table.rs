//! `bench live`'s tables (Markdown) and plots: fps and latency p99 against
//! samples, one line per shadow-light count; the soak's growth.

use std::path::Path;

use super::soak::Soak;
use super::{Figures, LiveBench, LIGHTS};
use crate::error::Error;
use crate::plot::{palette, Plot, Scale, Series};
use crate::render::seethrough::report::Spread;

/// The stages a frame's time is spent in, as the table names them.
const STAGES: [&str; 4] = ["upload", "tracking", "render", "present"];

/// Writes `live_fps.png` and `live_latency_p99.png` into `dir`.
pub fn plot(b: &LiveBench, dir: &Path) -> Result<(), Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
    let size = format!("2×{}×{}", b.size.0, b.size.1);
    let series = |f: &dyn Fn(&Figures) -> f64| -> Vec<Series> {
        LIGHTS
            .iter()
            .enumerate()
            .map(|(k, &l)| {
                let pts = b
                    .rows
                    .iter()
                    .filter(|r| r.lights == l)
                    .map(|r| (r.samples as f64, f(&r.moving)))
                    .collect();
                Series::new(format!("{l} shadow lights"), pts, palette(k))
            })
            .collect()
    };
    for (file, title, y, f) in [
        (
            "live_fps.png",
            "frames per second",
            "fps",
            &(|m: &Figures| m.fps) as &dyn Fn(&Figures) -> f64,
        ),
        (
            "live_latency_p99.png",
            "latency p99, capture → read-back",
            "ms",
            &|m: &Figures| m.latency_ms.p99,
        ),
    ] {
        Plot {
            title: format!("bench live {size} on {}: {title}", short(&b.adapter)),
            x_label: "accumulation samples".into(),
            y_label: y.into(),
            x_scale: Scale::Log10,
            series: series(f),
            ..Plot::default()
        }
        .write_png(&dir.join(file))?;
    }
    Ok(())
}

/// The adapter's name up to its first parenthesis ("llvmpipe").
fn short(adapter: &str) -> &str {
    adapter.split(" (").next().unwrap_or(adapter).trim()
}

fn reg(f: Option<&Figures>) -> [String; 2] {
    match f.and_then(|f| f.registration_px) {
        Some(r) => r.map(|s| format!("{:.2} / {:.2}", s.p50, s.p99)),
        None => ["–".into(), "–".into()],
    }
}

fn spread3(s: &Spread) -> String {
    format!("{:.1} / {:.1} / {:.1}", s.p50, s.p99, s.max)
}

/// The table (Markdown) and what it says.
pub fn table(b: &LiveBench) -> String {
    let mut s = format!(
        "The live loop headless on {}: 2×{}×{} eyes, the simulator at {}×{} samples a pixel; {} frames \
         measured after {} warm-up frames per run, on the real clock. Every configuration forced (no budget); \
         the probe: {} ({} lights). The head on {}{}. Times in ms; latency is \
         capture (mid-exposure) → read-back; stages are p50 (render includes the lens pre-distortion and \
         the read-back; present is writing frames out, none here); work is the p50 of upload + render + \
         present (the loop's own time a frame: the camera's 60 fps caps fps, 1000/work is what the loop \
         could do); source is the p50 of the source's `next_frame` in the loop (waiting for the exposure \
         to end, then the simulator's render); registration is px RMS in the eye's own pixels against the video shown, p50 / p99.\n\n",
        b.source,
        b.size.0,
        b.size.1,
        b.sim_antialias,
        b.sim_antialias,
        b.frames,
        b.warmup,
        b.illumination.0,
        b.illumination.1,
        b.motion,
        if b.tracking { " (moving), then still (rest)" } else { "" },
    );
    if !b.tracking {
        s += "**Tracking off**: the scene is streamed without its marker and the object is drawn at the \
              simulator's marker pose at rest, so the pose is the simulator's, not a measurement, and \
              registration is not measured (no rest runs; tracking and tracked say nothing).\n\n";
    }
    s += "samples | lights | fps | work | source | latency p50 / p99 / max | upload | tracking | render \
          | present | dropped | stale | tracked | moving L | moving R | rest L | rest R\n";
    s += "---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---\n";
    for r in &b.rows {
        let m = &r.moving;
        let [ml, mr] = reg(Some(m));
        let [rl, rr] = reg(r.rest.as_ref());
        let lights = if m.lights_drawn == r.lights {
            r.lights.to_string()
        } else {
            format!("{} ({} drawn)", r.lights, m.lights_drawn)
        };
        s += &format!(
            "{} | {lights} | {:.1} | {:.1} | {:.1} | {} | {:.2} | {:.2} | {:.1} | {:.1} | {} | {} | {}/{} | {ml} | {mr} | {rl} | {rr}\n",
            r.samples,
            m.fps,
            m.work_ms,
            m.source_ms,
            spread3(&m.latency_ms),
            m.stages_ms[0],
            m.stages_ms[1],
            m.stages_ms[2],
            m.stages_ms[3],
            m.dropped,
            m.stale,
            m.tracked,
            m.frames,
        );
    }
    let sim = &b.sim_render_ms;
    s += &format!(
        "\nThe simulator alone (`GpuSimHmd::render`, both eyes traced, exposed and read back): p50 {:.1} ms, \
         p99 {:.1} ms, max {:.1} ms a frame. It renders inside the source's `next_frame`, on the loop's \
         thread and the same GPU: in series with the loop's work and inside its latency.\n",
        sim.p50, sim.p99, sim.max
    );
    s += &format!("\n{}\n", bottleneck(b));
    s
}

/// Which of the simulator's render and the loop's stages takes the most of
/// a frame, per configuration.
pub fn bottleneck(b: &LiveBench) -> String {
    let mut counts = [0usize; 5];
    for r in &b.rows {
        let mut times = vec![b.sim_render_ms.p50];
        times.extend([0, 2, 3].map(|i| r.moving.stages_ms[i]));
        let (k, _) = times
            .iter()
            .enumerate()
            .max_by(|a, c| a.1.total_cmp(c.1))
            .unwrap_or((0, &0.0));
        counts[k] += 1;
    }
    let names = ["the simulator's render", "upload", "render", "present"];
    let mut parts: Vec<String> = names
        .iter()
        .zip(counts)
        .filter(|(_, c)| *c > 0)
        .map(|(n, c)| format!("{n} in {c} of {}", b.rows.len()))
        .collect();
    parts.sort();
    let span = |k: usize| -> String {
        b.rows
            .get(k)
            .map(|r| {
                let m = &r.moving;
                format!(
                    "{} samples, {} lights: simulator {:.1}, {} {:.2}, {} {:.2}, {} {:.1}, {} {:.1}",
                    r.samples,
                    r.lights,
                    b.sim_render_ms.p50,
                    STAGES[0],
                    m.stages_ms[0],
                    STAGES[1],
                    m.stages_ms[1],
                    STAGES[2],
                    m.stages_ms[2],
                    STAGES[3],
                    m.stages_ms[3]
                )
            })
            .unwrap_or_default()
    };
    format!(
        "The largest per-frame time (p50; the simulator's measured alone): {}. Lightest and heaviest: {}; {} \
         (ms; tracking runs on its own thread, but shares the CPU).",
        parts.join(", "),
        span(0),
        span(b.rows.len().saturating_sub(1))
    )
}

/// The soak's table (Markdown).
pub fn soak_table(s: &Soak) -> String {
    let mut t = format!(
        "One run of {} frames at 2×{}×{} on {}, {} samples and {} shadow lights (the profile's), {}, sampled \
         every {} frames: RSS (`/proc/self/statm`) and the mean frame time since the sample before. Growth: \
         the mean of the first 10% of the samples against the last 10%, and a least-squares slope.\n\n",
        s.frames,
        s.size.0,
        s.size.1,
        s.adapter,
        s.config.0,
        s.config.1,
        if s.tracking {
            "tracked"
        } else {
            "tracking off (the simulator's rest pose)"
        },
        s.every,
    );
    t += "quantity | first 10% | last 10% | change | slope per 1000 frames\n---|---|---|---|---\n";
    for (name, g, unit) in [("RSS", &s.rss, "MiB"), ("frame time", &s.frame_ms, "ms")] {
        t += &format!(
            "{name} ({unit}) | {:.2} | {:.2} | {:+.2} | {:+.4}\n",
            g.first,
            g.last,
            g.last - g.first,
            g.slope_per_1000
        );
    }
    let by_design = s.record_bytes as f64 * 1000.0 / (1 << 20) as f64;
    t += &format!(
        "\nOver the run: {:.1} fps; latency p50 / p99 / max {}; {} dropped, {} stale. By design the loop keeps \
         every frame's record for its report ({} bytes a frame: {:.3} MiB per 1000 frames) and the soak one \
         latency (8 bytes a frame, allocated up front); the RSS slope beyond that is growth elsewhere.\n",
        s.fps,
        spread3(&s.latency_ms),
        s.dropped,
        s.stale,
        s.record_bytes,
        by_design,
    );
    t
}
