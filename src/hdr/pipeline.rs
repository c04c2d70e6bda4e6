//! Stack → response → radiance map, as the CLI and `capture` run it.

use super::debevec::{self, Lambda, RecoveryReport, Weighting};
use super::merge::{fits_in_memory, merge_stack, MergeOptions};
use super::merge_tiled::merge_images;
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
    let first = stack.load(0, None)?;
    if fits_in_memory(&first, stack.frames.len()) {
        return recover_from_images(&stack.load_rest(first)?, stack, opts);
    }
    recover_streaming(stack, first, opts)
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

/// Recovers (unless given) the response and merges the stack. When the
/// response is recovered the frames are already decoded, so a stack that
/// fits in memory is merged from them rather than decoded a second time.
pub fn stack_to_radiance(
    stack: &ExposureStack,
    response: Option<Response>,
    recover: &RecoverOptions,
    merge: &MergeOptions,
) -> Result<(RadianceMap, Response, Option<RecoveryReport>), Error> {
    let (map, response, report) = match response {
        Some(r) => (merge_stack(stack, &r, merge)?, r, None),
        None => {
            let first = stack.load(0, None)?;
            if fits_in_memory(&first, stack.frames.len()) {
                let images = stack.load_rest(first)?;
                let (r, report) = recover_from_images(&images, stack, recover)?;
                (
                    merge_images(&images, &stack.frames, &r, merge, &stack.camera_id)?,
                    r,
                    report,
                )
            } else {
                // Too big to hold decoded: sampled, then merged, one frame at a time.
                let (r, report) = recover_streaming(stack, first, recover)?;
                (merge_stack(stack, &r, merge)?, r, report)
            }
        }
    };
    if let Some((i, what)) = map.audit() {
        return Err(Error::invalid(
            "the merge",
            format!("internal: pixel {i} has {what}; please report this"),
        ));
    }
    Ok((map, response, report))
}
