//! Stack → response → radiance map, as the CLI and `capture` run it.

use super::debevec::{self, Lambda, RecoveryReport, Weighting};
use super::merge::{fits_in_memory, merge_stack, MergeOptions};
use super::merge_tiled::merge_images;
use super::radiance::RadianceMap;
use super::response::Response;
use super::samples::Samples;
use super::stack::ExposureStack;
use crate::error::Error;
use crate::io::png::RgbImage;

/// Response-recovery methods.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// Debevec & Malik (default).
    Debevec {
        /// Data weights.
        weighting: Weighting,
        /// Smoothness.
        lambda: Lambda,
    },
    /// Robertson et al., this many iterations.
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
            method: Method::Debevec {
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

/// Loads every frame (checking sizes and depths agree) and recovers the
/// response. Recovery needs every frame at once; the merge does not.
pub fn recover_response(
    stack: &ExposureStack,
    opts: &RecoverOptions,
) -> Result<(Response, Option<RecoveryReport>), Error> {
    recover_from_images(&stack.load_all()?, stack, opts)
}

/// Recovers the response from the stack's already decoded frames.
pub fn recover_from_images(
    images: &[RgbImage],
    stack: &ExposureStack,
    opts: &RecoverOptions,
) -> Result<(Response, Option<RecoveryReport>), Error> {
    let bits = images.first().map_or(8, |im| im.bit_depth);
    if let Method::Linear = opts.method {
        return Ok((Response::linear(bits), None));
    }
    if images.len() < 2 {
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
    let t = std::time::Instant::now();
    let samples = Samples::select(images, &eff, opts.samples);
    let selection = t.elapsed();
    let unusable = || {
        Error::bad_input(
            &stack.frames[0].path,
            "no pixel is well exposed in two frames: every frame clipped or black?",
        )
    };
    match opts.method {
        Method::Debevec { weighting, lambda } => {
            let (r, mut rep) = debevec::recover(&samples, weighting, lambda).ok_or_else(unusable)?;
            rep.elapsed += selection;
            Ok((r, Some(rep)))
        }
        Method::Robertson(iters) => Ok((super::robertson::recover(&samples, iters).ok_or_else(unusable)?, None)),
        Method::Linear => unreachable!("handled above"),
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
            let images = stack.load_all()?;
            let (r, report) = recover_from_images(&images, stack, recover)?;
            let map = if fits_in_memory(&images[0], images.len()) {
                merge_images(&images, &stack.frames, &r, merge, &stack.camera_id)?
            } else {
                drop(images);
                merge_stack(stack, &r, merge)?
            };
            (map, r, report)
        }
    };
    if let Some((i, what)) = map.audit() {
        return Err(Error::bad_input(
            "<merge>",
            format!("internal: pixel {i} has {what}; please report this"),
        ));
    }
    Ok((map, response, report))
}
