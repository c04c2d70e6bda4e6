//! `lightprobe response` and `lightprobe merge`.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use lightprobe::hdr::debevec::{self, Lambda, Weighting};
use lightprobe::hdr::merge::{MergeOptions, MergeWeighting};
use lightprobe::hdr::pipeline::{recover_response, stack_to_radiance, Method, RecoverOptions};
use lightprobe::hdr::stack::ExposureStack;
use lightprobe::hdr::Response;
use lightprobe::io::exr::{write_radiance_exr_with, ExrCompression, Precision};

/// Recovery methods on the command line.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum MethodArg {
    /// The model the data choose: linear, a spline in ln z, or Debevec & Malik's free-form curve.
    Auto,
    /// Debevec & Malik 1997 (free-form).
    Debevec,
    /// Robertson et al. 2003.
    Robertson,
    /// A linear response (RAW).
    Linear,
}

/// Weights on the command line.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum WeightsArg {
    /// Inverse noise variance.
    Noise,
    /// Debevec's hat.
    Hat,
}

/// Options shared by `response` and `merge`.
#[derive(Args, Debug)]
pub struct RecoverArgs {
    /// Response-recovery method.
    #[arg(long, value_enum, default_value_t = MethodArg::Auto)]
    pub method: MethodArg,
    /// Smoothness λ (a number ≥ 0), or `auto` (5-fold cross-validation).
    #[arg(long, default_value_t = Lambda::Fixed(debevec::DEFAULT_LAMBDA), value_parser = parse_lambda)]
    pub lambda: Lambda,
    /// Weights.
    #[arg(long, value_enum, default_value_t = WeightsArg::Noise)]
    pub weights: WeightsArg,
    /// Pixels sampled for recovery.
    #[arg(long, default_value_t = 2000)]
    pub samples: usize,
    /// Sensor electrons at full scale (noise model). Default: `merge`
    /// measures it from the stack's repeated exposures, else 11760 (the
    /// simulator's sensor).
    #[arg(long)]
    pub full_well_e: Option<f64>,
    /// Sensor read noise, electrons (noise model). Default: as --full-well-e, else 4.
    #[arg(long)]
    pub read_noise_e: Option<f64>,
}

/// `--lambda`: a finite number ≥ 0, or `auto`.
fn parse_lambda(s: &str) -> std::result::Result<Lambda, String> {
    if s == "auto" {
        return Ok(Lambda::Auto);
    }
    let l: f64 = s.parse().map_err(|e| format!("{s:?}: a number or `auto` ({e})"))?;
    if !(l.is_finite() && l >= 0.0) {
        return Err(format!("{l} must be a finite number ≥ 0"));
    }
    Ok(Lambda::Fixed(l))
}

impl RecoverArgs {
    /// The noise model given (or the default sensor's) and whether it was given.
    fn noise(&self) -> Result<(f64, f64, bool)> {
        let (w, r) = (self.full_well_e.unwrap_or(11_760.0), self.read_noise_e.unwrap_or(4.0));
        if !(w > 0.0 && r >= 0.0) {
            bail!("--full-well-e must be positive and --read-noise-e non-negative");
        }
        Ok((w, r, self.full_well_e.is_some() || self.read_noise_e.is_some()))
    }

    fn options(&self) -> Result<RecoverOptions> {
        let (full_well_e, read_noise_e, _) = self.noise()?;
        let lambda = self.lambda;
        let weighting = match self.weights {
            WeightsArg::Hat => Weighting::Hat,
            WeightsArg::Noise => Weighting::Noise {
                full_well_e,
                read_noise_e,
            },
        };
        let method = match self.method {
            MethodArg::Auto => Method::Auto { weighting, lambda },
            MethodArg::Debevec => Method::Debevec { weighting, lambda },
            MethodArg::Robertson => Method::Robertson(lightprobe::hdr::robertson::MAX_ROUNDS),
            MethodArg::Linear => Method::Linear,
        };
        Ok(RecoverOptions {
            method,
            samples: self.samples.max(50),
        })
    }
}

/// `lightprobe response`.
#[derive(Args, Debug)]
pub struct ResponseCmd {
    /// Exposure list (`PATH SECONDS [gain=G] [nd=T]`) or a capture's manifest.json.
    #[arg(long)]
    pub list: PathBuf,
    /// Output CSV (`code,r,g,b`).
    #[arg(long)]
    pub out: PathBuf,
    /// Also plot the curve as PNG (default: the CSV's name with .png).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    pub recover: RecoverArgs,
}

/// `lightprobe merge`.
#[derive(Args, Debug)]
pub struct MergeCmd {
    /// Exposure list (`PATH SECONDS [gain=G] [nd=T]`) or a capture's manifest.json.
    #[arg(long)]
    pub list: PathBuf,
    /// Output radiance map: `.exr` (f32; `--half` for half floats) or `.hdr` (RGBE).
    #[arg(long)]
    pub out: PathBuf,
    /// A known response CSV; recovered from the stack if absent.
    #[arg(long)]
    pub response: Option<PathBuf>,
    /// Write half-float EXR (a scale is stored if the peak exceeds 65504).
    #[arg(long)]
    pub half: bool,
    /// EXR compression, all lossless: piz (smallest; the default), zip, rle or none (fastest to write).
    #[arg(long)]
    pub compression: Option<ExrCompression>,
    /// Codes at or above this fraction of full scale are clipped.
    #[arg(long, default_value_t = 0.98)]
    pub clip: f64,
    /// Codes at or below this fraction of full scale are dark.
    #[arg(long, default_value_t = 0.01)]
    pub dark: f64,
    #[command(flatten)]
    pub recover: RecoverArgs,
}

/// Runs `response`.
pub fn response(cmd: ResponseCmd) -> Result<()> {
    let stack = ExposureStack::read(&cmd.list)?;
    let (r, report) = recover_response(&stack, &cmd.recover.options()?)?;
    r.write_csv(&cmd.out)?;
    let plot = cmd.plot.unwrap_or_else(|| cmd.out.with_extension("png"));
    lightprobe::hdr::response::plot(&r, &plot)?;
    if let Some(rep) = report {
        let mid = r.codes() / 2;
        if let Some(why) = &rep.choice {
            println!("{why}");
        }
        println!(
            "{}: {} {} codes from {} samples × {} frames in {:.1} ms (frames already decoded), λ = {}, residual (ln) {}, condition {}",
            cmd.out.display(),
            rep.model,
            r.codes(),
            rep.samples,
            stack.frames.len(),
            rep.elapsed.as_secs_f64() * 1e3,
            triple(rep.lambda, |v| format!("{v}")),
            triple(rep.residual_rms, |v| format!("{v:.4}")),
            triple(rep.condition, |v| if v.is_finite() { format!("{v:.1e}") } else { "n/a".into() }),
        );
        println!(
            "scale: g({mid}) = 0 in each channel, so radiance is linearised DN/s with code {mid} = {mid} DN (shift taken off, ln: {}); codes 1–{} span {} stops",
            triple(rep.scale_ln, |v| format!("{v:.4}")),
            r.codes() - 2,
            triple(rep.span_stops, |v| format!("{v:.2}")),
        );
        for w in &rep.warnings {
            tracing::warn!("{w}");
        }
    } else {
        println!("{}: {} codes", cmd.out.display(), r.codes());
    }
    println!("plot: {}", plot.display());
    Ok(())
}

/// Runs `merge`.
pub fn merge(cmd: MergeCmd) -> Result<()> {
    if !(cmd.clip > cmd.dark && cmd.clip <= 1.0 && cmd.dark >= 0.0) {
        bail!("need 0 ≤ --dark < --clip ≤ 1");
    }
    let ext = cmd
        .out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let exr = match ext.as_deref() {
        Some("exr") => true,
        Some("hdr") | Some("pic") => false,
        _ => bail!("--out {}: use a .exr or .hdr file name", cmd.out.display()),
    };
    if !exr && (cmd.half || cmd.compression.is_some()) {
        bail!("--half and --compression apply to .exr output; drop them, or write a .exr file");
    }
    let stack = ExposureStack::read(&cmd.list)?;
    let response = cmd.response.as_deref().map(Response::read_csv).transpose()?;
    let (full_well_e, read_noise_e, given) = cmd.recover.noise()?;
    let weighting = match cmd.recover.weights {
        WeightsArg::Hat => MergeWeighting::Hat,
        WeightsArg::Noise => MergeWeighting::NoiseOptimal {
            full_well_e,
            read_noise_e,
        },
    };
    let opts = MergeOptions {
        weighting,
        clip: cmd.clip,
        dark: cmd.dark,
        measure_noise: !given,
    };
    let made = stack_to_radiance(&stack, response, &cmd.recover.options()?, &opts)?;
    let (map, report) = (made.map, made.report);
    println!("{}", made.noise.line);
    if !made.outliers.is_empty() {
        println!("{}", made.outliers);
    }
    for w in &made.warnings {
        tracing::warn!("{w}");
    }
    if let Some(rep) = &report {
        if let Some(why) = &rep.choice {
            println!("{why}");
        }
        for w in &rep.warnings {
            tracing::warn!("{w}");
        }
    }
    let t = std::time::Instant::now();
    if exr {
        let precision = if cmd.half { Precision::Half } else { Precision::F32 };
        write_radiance_exr_with(&cmd.out, &map, precision, cmd.compression.unwrap_or_default())?
    } else {
        lightprobe::io::rgbe::write_rgbe(&cmd.out, &map)?
    }
    tracing::debug!(elapsed = ?t.elapsed(), "written");
    let clipped = map
        .flags
        .iter()
        .filter(|f| **f & lightprobe::image::FLAG_CLIPPED != 0)
        .count();
    let dark = map
        .flags
        .iter()
        .filter(|f| **f & lightprobe::image::FLAG_DARK != 0)
        .count();
    println!(
        "{}: {}×{} from {} frames; {clipped} pixels clipped in every frame (lower bounds), {dark} dark in every frame (upper bounds)",
        cmd.out.display(),
        map.width,
        map.height,
        stack.frames.len()
    );
    Ok(())
}

/// Formats a per-channel triple as `r/g/b`.
fn triple(v: [f64; 3], f: impl Fn(f64) -> String) -> String {
    v.map(f).join("/")
}
