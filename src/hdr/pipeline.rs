//! Stack → response → radiance map, as the CLI and `capture` run it.

use super::debevec::{self, Lambda, RecoveryReport, Weighting};
use super::merge::{load_stack, merge_stack, MergeOptions, MergeWeighting};
use super::merge_tiled::merge_images;
use super::noise::{estimate, NoiseEstimate};
use super::response::Response;
use super::samples::{SampleSource, Samples};
use super::stack::ExposureStack;
use crate::error::Error;
use crate::image::RadianceMap;
use crate::image::RgbImage;

/// Response-recovery methods.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// The model the data choose (the default): linear, a spline or
    /// Debevec–Malik's free-form curve, by held-out residual
    /// ([`super::choose`]).
    Auto {
        /// Data weights.
        weighting: Weighting,
        /// Smoothness of the free-form candidate.
        lambda: Lambda,
    },
    /// Debevec & Malik's free-form curve.
    Debevec {
        /// Data weights.
        weighting: Weighting,
        /// Smoothness.
        lambda: Lambda,
    },
    /// Robertson et al., at most this many rounds (it stops on convergence).
    Robertson(usize),
    /// A linear response (RAW, or a known linear camera).
    Linear,
}

/// Recovery settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecoverOptions {
    /// Method.
    pub method: Method,
    /// Samples to draw.
    pub samples: usize,
}

impl Default for RecoverOptions {
    fn default() -> Self {
        RecoverOptions {
            method: Method::Auto {
                weighting: Weighting::Noise {
                    full_well_e: 11_760.0,
                    read_noise_e: 4.0,
                },
                lambda: Lambda::Fixed(debevec::DEFAULT_LAMBDA),
            },
            samples: 2000,
        }
    }
}

/// Loads the frames (checking sizes and depths agree) and recovers the
/// response. A stack that fits the in-cache budget is decoded at once, in
/// parallel; a bigger one is decoded one frame at a time into a
/// [`SampleSource`], so recovery, like the merge, needs O(pixels) memory.
pub fn recover_response(
    stack: &ExposureStack,
    opts: &RecoverOptions,
) -> Result<(Response, Option<RecoveryReport>), Error> {
    match load_stack(stack)? {
        Ok(images) => recover_from_images(&images, stack, opts),
        Err(first) => recover_streaming(stack, first, opts),
    }
}

/// [`recover_response`] one frame at a time, from an already decoded frame 0.
fn recover_streaming(
    stack: &ExposureStack,
    first: RgbImage,
    opts: &RecoverOptions,
) -> Result<(Response, Option<RecoveryReport>), Error> {
    let Some(eff) = recoverable(stack, opts)? else {
        return Ok((Response::linear(first.bit_depth), None));
    };
    let mut source = SampleSource::new(&eff);
    let t = std::time::Instant::now();
    let (size, bits) = ((first.width, first.height), first.bit_depth);
    source.push(first);
    // Selection's own time, without the decoding.
    let mut selection = t.elapsed();
    for i in 1..stack.frames.len() {
        let im = stack.load_like(i, size, bits)?;
        let t = std::time::Instant::now();
        source.push(im);
        selection += t.elapsed();
    }
    let t = std::time::Instant::now();
    let samples = source
        .select(opts.samples)
        .ok_or_else(|| Error::invalid("the recovery", "internal: a frame was not sampled; please report this"))?;
    solve(&samples, selection + t.elapsed(), stack, opts)
}

/// Recovers the response from the stack's already decoded frames.
pub fn recover_from_images(
    images: &[RgbImage],
    stack: &ExposureStack,
    opts: &RecoverOptions,
) -> Result<(Response, Option<RecoveryReport>), Error> {
    let bits = images.first().map_or(8, |im| im.bit_depth);
    let Some(eff) = recoverable(stack, opts)? else {
        return Ok((Response::linear(bits), None));
    };
    let t = std::time::Instant::now();
    let samples = Samples::select(images, &eff, opts.samples);
    tracing::debug!(elapsed = ?t.elapsed(), "sampled");
    solve(&samples, t.elapsed(), stack, opts)
}

/// The frames' effective exposures if the method needs a solve (`None` for
/// `linear`), or why the stack cannot determine a response.
fn recoverable(stack: &ExposureStack, opts: &RecoverOptions) -> Result<Option<Vec<f64>>, Error> {
    if let Method::Linear = opts.method {
        return Ok(None);
    }
    if stack.frames.len() < 2 {
        return Err(Error::bad_input(
            &stack.frames[0].path,
            "one frame cannot determine a response: give two or more exposures, or use --method linear / --response CSV",
        ));
    }
    let eff: Vec<f64> = stack.frames.iter().map(|f| f.effective_s()).collect();
    if eff.iter().all(|t| (t / eff[0] - 1.0).abs() < 1e-9) {
        return Err(Error::bad_input(
            &stack.frames[0].path,
            "every frame has the same exposure: the response is unobservable (use --method linear or --response CSV)",
        ));
    }
    Ok(Some(eff))
}

/// Solves for the response from drawn samples; `selection` is the time the
/// drawing took (added to the report's).
fn solve(
    samples: &Samples,
    selection: std::time::Duration,
    stack: &ExposureStack,
    opts: &RecoverOptions,
) -> Result<(Response, Option<RecoveryReport>), Error> {
    let unusable = || {
        Error::bad_input(
            &stack.frames[0].path,
            "no pixel is well exposed in two frames: every frame clipped or black?",
        )
    };
    match opts.method {
        Method::Auto { weighting, lambda } => {
            let (r, mut rep, choice) = super::choose::recover(samples, weighting, lambda).ok_or_else(unusable)?;
            rep.elapsed += selection;
            if samples.bits > 8 && choice.model != super::choose::Model::Linear {
                rep.warnings.push(format!(
                    "this {}-bit stack's response is not linear: it departs from a linear one by {:.1}% at code {}, more than its noise allows. Deep codes are usually a sensor's linear output: if these frames are RAW, check the converter for a tone curve or a black level left in; --method linear forces a linear response",
                    samples.bits,
                    choice.from_linear.0 * 100.0,
                    choice.from_linear.1
                ));
            }
            tracing::debug!("{}", choice.why);
            rep.choice = Some(choice.why);
            Ok((r, Some(rep)))
        }
        Method::Debevec { weighting, lambda } => {
            let (r, mut rep) = debevec::recover(samples, weighting, lambda).ok_or_else(unusable)?;
            rep.elapsed += selection;
            Ok((r, Some(rep)))
        }
        Method::Robertson(iters) => {
            let (r, mut rep) = super::robertson::recover(samples, iters).ok_or_else(unusable)?;
            rep.elapsed += selection;
            Ok((r, Some(rep)))
        }
        Method::Linear => Ok((Response::linear(samples.bits), None)),
    }
}

/// What [`stack_to_radiance`] made.
#[derive(Clone, Debug)]
pub struct Radiance {
    /// The radiance map.
    pub map: RadianceMap,
    /// The response used.
    pub response: Response,
    /// The recovery's report (`None` for a given response).
    pub report: Option<RecoveryReport>,
    /// The noise model the merge used, and where it came from.
    pub noise: NoiseUsed,
    /// Frames that disagreed: each frame's observations left out as
    /// outliers, in a line (empty: none, or not tested).
    pub outliers: String,
    /// What the user should know: a frame that disagrees as a whole.
    pub warnings: Vec<String>,
}

/// A frame whose observations fail the outlier test this often disagrees
/// as a whole (its own curve, motion across it, a light that changed).
pub const FRAME_DISAGREES: f64 = 0.05;

/// The outlier line and the whole-frame warnings of a merged map.
fn outlier_report(map: &RadianceMap, stack: &ExposureStack) -> (String, Vec<String>) {
    let o = &map.meta.outliers;
    let total: u64 = o.iter().map(|e| e.0).sum();
    if total == 0 {
        return (String::new(), Vec::new());
    }
    let name = |j: usize| {
        stack.frames[j]
            .path
            .file_name()
            .map_or_else(|| format!("frame {j}"), |n| n.to_string_lossy().into_owned())
    };
    let per: Vec<String> = o
        .iter()
        .enumerate()
        .filter(|(_, e)| e.0 > 0)
        .map(|(j, e)| format!("{} {} ({:.2}%)", name(j), e.0, 100.0 * e.0 as f64 / e.1.max(1) as f64))
        .collect();
    let line = format!(
        "outliers: {total} observations disagreed with their pixel's other frames by more than {}σ and were left out (flag 4): {}",
        super::merge_tiled::OUTLIER_SIGMA,
        per.join(", ")
    );
    // The worst first: a frame with its own curve bends the recovered one,
    // and a neighbour can then fail more often too.
    let mut bad: Vec<(usize, &(u64, u64))> = o
        .iter()
        .enumerate()
        .filter(|(_, e)| e.1 > 0 && e.0 as f64 > FRAME_DISAGREES * e.1 as f64)
        .collect();
    bad.sort_by(|a, b| (b.1 .0 as f64 / b.1 .1 as f64).total_cmp(&(a.1 .0 as f64 / a.1 .1 as f64)));
    let warnings = bad
        .into_iter()
        .map(|(j, e)| {
            format!(
                "{} disagrees with the other frames at {:.1}% of its pixels (left out there): motion, a light that changed, or a frame the camera processed differently (its own tone curve); re-shoot it, or drop it from the list",
                name(j),
                100.0 * e.0 as f64 / e.1 as f64
            )
        })
        .collect();
    (line, warnings)
}

/// The merge's noise model and its source.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseUsed {
    /// Electrons at full scale (`None` for hat weights).
    pub full_well_e: Option<f64>,
    /// Read noise, electrons.
    pub read_noise_e: Option<f64>,
    /// `measured` (from the stack), `given` (the caller's) or `assumed`
    /// (the caller's, because the stack repeats no exposure), or `hat`.
    pub source: &'static str,
    /// The measurement, when there is one.
    pub estimate: Option<NoiseEstimate>,
    /// One line for the report.
    pub line: String,
}

/// The default options, with a known noise model (a camera profile's
/// electrons at full scale and read noise) where there is one: then used
/// by the recovery's weights and the merge, and not measured.
pub fn options_with_noise(known: Option<(f64, f64)>) -> (RecoverOptions, MergeOptions) {
    let (mut recover, mut merge) = (RecoverOptions::default(), MergeOptions::default());
    if let Some((full_well_e, read_noise_e)) = known {
        merge.weighting = MergeWeighting::NoiseOptimal {
            full_well_e,
            read_noise_e,
        };
        merge.measure_noise = false;
        if let Method::Auto { lambda, .. } = recover.method {
            recover.method = Method::Auto {
                weighting: Weighting::Noise {
                    full_well_e,
                    read_noise_e,
                },
                lambda,
            };
        }
    }
    (recover, merge)
}

impl Radiance {
    /// What a capture's manifest records of how the map was made.
    pub fn record(&self) -> crate::manifest::HdrRecord {
        let rep = self.report.as_ref();
        let n = &self.noise;
        crate::manifest::HdrRecord {
            response_model: rep.map_or_else(|| "given".into(), |r| r.model.clone()),
            response_choice: rep.and_then(|r| r.choice.clone()),
            noise_source: if n.source == "given" { "profile" } else { n.source }.into(),
            full_well_e: n.full_well_e,
            full_well_se: n.estimate.as_ref().map(|e| e.full_well_se[1]),
            read_noise_e: n.read_noise_e,
            read_noise_se: n.estimate.as_ref().map(|e| e.read_noise_se[1]),
            noise: n.line.clone(),
            outliers: self.outliers.clone(),
        }
    }
}

/// Chooses the merge's noise model: measured from the stack when `opts`
/// asks and the frames repeat an exposure, else `opts`' own.
fn noise_model(
    images: Option<&[RgbImage]>,
    stack: &ExposureStack,
    r: &Response,
    opts: &MergeOptions,
) -> (MergeOptions, NoiseUsed) {
    let MergeWeighting::NoiseOptimal {
        full_well_e,
        read_noise_e,
    } = opts.weighting
    else {
        let used = NoiseUsed {
            full_well_e: None,
            read_noise_e: None,
            source: "hat",
            estimate: None,
            line: "hat weights: no noise model".into(),
        };
        return (opts.clone(), used);
    };
    let estimate = match images {
        Some(im) if opts.measure_noise => estimate(im, &stack.frames, r),
        _ => None,
    };
    if let Some(e) = estimate {
        let (w, s) = e.model();
        let mut o = opts.clone();
        o.weighting = MergeWeighting::NoiseOptimal {
            full_well_e: w,
            read_noise_e: s,
        };
        let used = NoiseUsed {
            full_well_e: Some(w),
            read_noise_e: Some(s),
            source: "measured",
            line: e.describe(),
            estimate: Some(e),
        };
        return (o, used);
    }
    let (source, line) = if opts.measure_noise {
        (
            "assumed",
            format!("noise model assumed: {full_well_e:.0} e⁻ at full scale, {read_noise_e:.1} e⁻ read noise; no exposure is repeated at one gain to measure it from (frames_per_stop ≥ 2, or any stop shot twice, measures it; --full-well-e and --read-noise-e give it)"),
        )
    } else {
        (
            "given",
            format!("noise model given: {full_well_e:.0} e⁻ at full scale, {read_noise_e:.1} e⁻ read noise"),
        )
    };
    let used = NoiseUsed {
        full_well_e: Some(full_well_e),
        read_noise_e: Some(read_noise_e),
        source,
        estimate: None,
        line,
    };
    (opts.clone(), used)
}

/// Recovers (unless given) the response, measures the noise model where
/// the stack repeats an exposure ([`MergeOptions::measure_noise`]) and
/// merges the stack. A stack that fits in memory is decoded once, for all
/// three; a bigger one is sampled and merged one frame at a time (and keeps
/// `merge`'s noise model: measuring needs the repeated frames together).
pub fn stack_to_radiance(
    stack: &ExposureStack,
    response: Option<Response>,
    recover: &RecoverOptions,
    merge: &MergeOptions,
) -> Result<Radiance, Error> {
    let t = std::time::Instant::now();
    // Decoded whole when it fits; else frame 0 starts the streaming path.
    let decoded = load_stack(stack)?;
    tracing::debug!(elapsed = ?t.elapsed(), "decoded");
    let t = std::time::Instant::now();
    let (response, report, images) = match (response, decoded) {
        (Some(r), d) => (r, None, d.ok()),
        (None, Ok(im)) => {
            let (r, rep) = recover_from_images(&im, stack, recover)?;
            (r, rep, Some(im))
        }
        // Too big to hold decoded: sampled, then merged, one frame at a time.
        (None, Err(first)) => {
            let (r, rep) = recover_streaming(stack, first, recover)?;
            (r, rep, None)
        }
    };
    tracing::debug!(elapsed = ?t.elapsed(), "response");
    let t = std::time::Instant::now();
    let (opts, noise) = noise_model(images.as_deref(), stack, &response, merge);
    tracing::debug!(elapsed = ?t.elapsed(), "noise model");
    let t = std::time::Instant::now();
    let map = match &images {
        Some(im) => merge_images(im, &stack.frames, &response, &opts, &stack.camera_id)?,
        None => merge_stack(stack, &response, &opts)?,
    };
    tracing::debug!(elapsed = ?t.elapsed(), "merged");
    if let Some((i, what)) = map.audit() {
        return Err(Error::invalid(
            "the merge",
            format!("internal: pixel {i} has {what}; please report this"),
        ));
    }
    let (outliers, warnings) = outlier_report(&map, stack);
    Ok(Radiance {
        map,
        response,
        report,
        noise,
        outliers,
        warnings,
    })
}
