//! `lightprobe bench live`: the live loop's benchmark (see
//! `lightprobe::bench::live`), its flags and its report.

use std::path::PathBuf;

use anyhow::Result;
use lightprobe::bench::live::{self, soak};

/// `bench live`'s flags.
#[derive(clap::Args, Clone, Debug)]
pub struct BenchLiveArgs {
    /// Folder for report.md and the PNG plots.
    #[arg(long, default_value = "target/bench-live")]
    pub out: PathBuf,
    /// Each eye's size, WxH (2×WxH in all; default 1280x720, with --soak 320x240).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Measured frames per run, after the warm-up.
    #[arg(long, default_value_t = 120)]
    pub frames: u64,
    /// Warm-up frames per run.
    #[arg(long, default_value_t = 10)]
    pub warmup: u64,
    /// Instead of the configurations, one long run of N frames: RSS and
    /// frame time every `--every` frames.
    #[arg(long, value_name = "N")]
    pub soak: Option<u64>,
    /// With --soak: a sample every this many frames.
    #[arg(long, default_value_t = 100)]
    pub every: u64,
    /// No marker tracking (a build without OpenCV): the object is drawn at
    /// the simulator's marker pose at rest, the scene without its marker.
    #[arg(long)]
    pub no_tracking: bool,
    /// Light the object with this capture's probe and lights (default: a
    /// uniform probe with four lights).
    #[arg(long)]
    pub capture: Option<PathBuf>,
    /// The HMD profile (its [sim] and measured [cameras]).
    #[arg(long, default_value = "configs/hmd-sim.toml")]
    pub config: PathBuf,
}

/// "1280x720" (or "2x1280x720", both eyes) → (1280, 720).
fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let parts: Vec<&str> = s.split(['x', '×']).collect();
    let parts = match parts.as_slice() {
        ["2", w, h] => [*w, *h],
        [w, h] => [*w, *h],
        _ => return Err(format!("{s}: give each eye's size as WxH, e.g. 1280x720")),
    };
    let n = |p: &str| p.trim().parse::<u32>().map_err(|e| format!("{s}: {e}"));
    Ok((n(parts[0])?, n(parts[1])?))
}

/// Runs the benchmark (or the soak), prints the table, writes the report.
pub fn bench_live(a: BenchLiveArgs) -> Result<()> {
    anyhow::ensure!((1..=10_000_000).contains(&a.frames), "--frames must be 1 to 10000000");
    if let Some(n) = a.soak {
        anyhow::ensure!((20..=10_000_000).contains(&n), "--soak must be 20 to 10000000 frames");
        anyhow::ensure!(
            (1..=n / 10).contains(&a.every),
            "--every must be 1 to a tenth of --soak ({}): the growth compares the first and last tenth of the samples",
            n / 10
        );
        let mut o = soak::SoakOptions::new(&a.config, n);
        o.every = a.every;
        o.size = a.size.unwrap_or(live::SOAK_SIZE);
        o.warmup = a.warmup;
        o.tracking = !a.no_tracking;
        o.capture = a.capture;
        let s = soak::soak(&o, &a.out)?;
        let json = serde_json::to_vec_pretty(&s)?;
        lightprobe::io::atomic::write_atomic(&a.out.join("soak.json"), &json)?;
        crate::report(&a.out, "lightprobe bench live --soak", &live::table::soak_table(&s))?;
        return Ok(());
    }
    let mut o = live::Options::new(&a.config);
    o.size = a.size.unwrap_or(live::DEFAULT_SIZE);
    o.frames = a.frames;
    o.warmup = a.warmup;
    o.tracking = !a.no_tracking;
    o.capture = a.capture;
    let b = live::run(&o, &a.out)?;
    let json = serde_json::to_vec_pretty(&b)?;
    lightprobe::io::atomic::write_atomic(&a.out.join("live.json"), &json)?;
    crate::report(&a.out, "lightprobe bench live", &live::table::table(&b))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::parse_size;

    #[test]
    fn sizes_parse_per_eye() {
        assert_eq!(parse_size("1280x720"), Ok((1280, 720)));
        assert_eq!(parse_size("2x320x240"), Ok((320, 240)));
        assert!(parse_size("1280").is_err());
    }
}
