//! Stack → response → radiance map, as the CLI and `capture` run it.

use super::debevec::{self, Lambda, RecoveryReport, Weighting};
use super::merge::{merge_stack, MergeOptions};
use super::radiance::RadianceMap;
use super::response::Response;
use super::samples::Samples;
use super::stack::ExposureStack;
use crate::error::Error;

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
    let mut images = Vec::with_capacity(stack.frames.len());
    for i in 0..stack.frames.len() {
        let size = images
            .first()
            .map(|im: &crate::io::png::RgbImage| (im.width, im.height));
        let im = stack.load(i, size)?;
        if let Some(first) = images.first() {
            if im.bit_depth != first.bit_depth {
                return Err(Error::bad_input(
                    &stack.frames[i].path,
                    "bit depth differs from the first frame",
                ));
            }
        }
        images.push(im);
    }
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
    let samples = Samples::select(&images, &eff, opts.samples);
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

/// Recovers (unless given) the response and merges the stack.
pub fn stack_to_radiance(
    stack: &ExposureStack,
    response: Option<Response>,
    recover: &RecoverOptions,
    merge: &MergeOptions,
) -> Result<(RadianceMap, Response, Option<RecoveryReport>), Error> {
    let (response, report) = match response {
        Some(r) => (r, None),
        None => recover_response(stack, recover)?,
    };
    let map = merge_stack(stack, &response, merge)?;
    if let Some((i, what)) = map.audit() {
        return Err(Error::bad_input(
            "<merge>",
            format!("internal: pixel {i} has {what}; please report this"),
        ));
    }
    Ok((map, response, report))
}
