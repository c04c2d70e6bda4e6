//! Aiming the rig: what the operator's page shows over the live preview
//! (the daemon's preview, `service::preview`, measures frames with these).
//!
//! - the ball's circle ([`find_ball`], the probe stage's detector on the
//!   frame's codes);
//! - a focus measure ([`focus`]): the variance of the Laplacian of the luma
//!   over the ball (Pech-Pacheco et al. 2000, *Diatom autofocusing in
//!   brightfield microscopy: a comparative study*, ICPR). It peaks when the
//!   ball's rim and reflections are sharpest; it has no absolute scale;
//! - the ball's clipped fraction at the plan's shortest and longest stops
//!   ([`plan_ends`], [`clipped`]), measured on frames shot at those stops;
//! - what to fix ([`warnings`]): the sun clipped at the shortest stop means an
//!   ND filter;
//! - the picture as JPEG ([`jpeg`]) and a frame's [`histogram`] for the
//!   bracket's per-stop thumbnails.

use std::time::Duration;

use crate::api::{Aim, ClipAt};
use crate::bracket::settle::{frame_stats, Roi};
use crate::bracket::{plan_bracket, Stop};
use crate::camera::CameraInfo;
use crate::config::Config;
use crate::envmap::LUMA_709;
use crate::error::Error;
use crate::geom::Circle;
use crate::image::Frame;

/// The ball in a frame: (cx, cy, r) in pixels, or why none was found.
/// `hint`: the last circle found (or the config's), which makes the search
/// local and fast.
pub fn find_ball(frame: &Frame, hint: Option<[f64; 3]>) -> Result<[f64; 3], String> {
    let max = frame.max_code().max(1) as f32;
    let img: Vec<[f32; 3]> = frame
        .pixels
        .chunks_exact(3)
        .map(|p| [p[0] as f32 / max, p[1] as f32 / max, p[2] as f32 / max])
        .collect();
    let hint = hint.map(|[cx, cy, radius]| Circle {
        cx,
        cy,
        radius,
        max_deviation: 0.0,
    });
    let found = crate::probe::ball::detect_ball(&img, frame.width, frame.height, hint);
    // A hint gone stale (the ball was moved): search the whole frame.
    let found = match (found, hint) {
        (Err(_), Some(_)) => crate::probe::ball::detect_ball(&img, frame.width, frame.height, None),
        (r, _) => r,
    };
    found.map(|c| [c.cx, c.cy, c.radius]).map_err(|e| e.to_string())
}

/// The luma of pixel (x, y) as a fraction of full scale.
fn luma(frame: &Frame, x: u32, y: u32, max: f64) -> f64 {
    (0..3).map(|c| LUMA_709[c] * frame.at(x, y, c) as f64).sum::<f64>() / max
}

/// Variance of the 4-neighbour Laplacian `4·Y(x,y) − Y(x±1,y) − Y(x,y±1)`
/// of the luma (fractions of full scale) over the pixels within 0.9 of the
/// ball's radius (the rim's own edge is the ball's, not the focus's), or
/// over the frame's central half without a circle. None for a region under
/// 9 pixels.
pub fn focus(frame: &Frame, circle: Option<[f64; 3]>) -> Option<f64> {
    let (w, h) = (frame.width as f64, frame.height as f64);
    let [cx, cy, r] = circle.map_or([w / 2.0, h / 2.0, 0.25 * w.min(h)], |[x, y, r]| [x, y, 0.9 * r]);
    let max = frame.max_code().max(1) as f64;
    let x0 = (cx - r).floor().max(1.0) as u32;
    let y0 = (cy - r).floor().max(1.0) as u32;
    let x1 = ((cx + r).ceil() as u32).min(frame.width.saturating_sub(2));
    let y1 = ((cy + r).ceil() as u32).min(frame.height.saturating_sub(2));
    let (mut n, mut sum, mut sum2) = (0usize, 0.0f64, 0.0f64);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            if dx * dx + dy * dy > r * r {
                continue;
            }
            let l = 4.0 * luma(frame, x, y, max)
                - luma(frame, x - 1, y, max)
                - luma(frame, x + 1, y, max)
                - luma(frame, x, y - 1, max)
                - luma(frame, x, y + 1, max);
            n += 1;
            sum += l;
            sum2 += l * l;
        }
    }
    (n >= 9).then(|| {
        let mean = sum / n as f64;
        (sum2 / n as f64 - mean * mean).max(0.0)
    })
}

/// Fraction of the ball's samples (or the frame's, without a circle) at or
/// over `clip` (a fraction of full scale).
pub fn clipped(frame: &Frame, circle: Option<[f64; 3]>, clip: f64) -> f64 {
    let roi = circle.map(|[cx, cy, r]| Roi { cx, cy, r });
    frame_stats(frame, roi, clip, 0.0).clipped
}

/// The shortest and the longest stop of the config's plan (`bracket.stops`,
/// the ND stops left out: the preview shoots without a filter) on this
/// camera, as the bracket would shoot them (clamped, stacked); none for an
/// empty or unreadable plan.
pub fn plan_ends(cfg: &Config, info: &CameraInfo) -> Option<(Stop, Stop)> {
    let mut cfg = cfg.clone();
    cfg.bracket.nd_stops.clear();
    let requested = super::requested_stops(&cfg).ok()?;
    let plan = plan_bracket(
        &requested,
        &info.limits,
        cfg.bracket.gain,
        cfg.bracket.frames_per_stop,
        info.on_demand,
    );
    let by = |s: &&Stop| s.exposure.as_secs_f64() * s.frames as f64;
    let shortest = plan.stops.iter().min_by(|a, b| by(a).total_cmp(&by(b)))?.clone();
    let longest = plan.stops.iter().max_by(|a, b| by(a).total_cmp(&by(b)))?.clone();
    Some((shortest, longest))
}

/// The exposure the preview is shown at: the geometric mean of the plan's
/// shortest and longest frame exposures, a picture in which the ball and
/// its surroundings both show.
pub fn view_exposure(shortest: &Stop, longest: &Stop) -> Duration {
    Duration::from_secs_f64((shortest.exposure.as_secs_f64() * longest.exposure.as_secs_f64()).sqrt())
}

/// A stop's clip as the aim reports it.
pub fn clip_at(stop: &Stop, frame: &Frame, circle: Option<[f64; 3]>, clip: f64) -> ClipAt {
    ClipAt {
        label: stop.label(),
        exposure_s: stop.exposure.as_secs_f64(),
        clipped: clipped(frame, circle, clip),
    }
}

/// What the operator should fix before capturing, from an aim's figures.
/// `nd_hint`: the optical density to suggest for the sun.
pub fn warnings(aim: &Aim, nd_hint: f64) -> Vec<String> {
    let mut w = Vec::new();
    match aim.circle {
        None => w.push(format!(
            "no ball found: {}",
            aim.circle_error.as_deref().unwrap_or("is it in view?")
        )),
        Some([cx, cy, r]) => {
            let (wd, ht) = (aim.width as f64, aim.height as f64);
            if cx - r < 0.0 || cy - r < 0.0 || cx + r > wd - 1.0 || cy + r > ht - 1.0 {
                w.push("the ball touches the frame's edge: centre it".into());
            }
            if r < 0.1 * wd.min(ht) {
                w.push(format!(
                    "the ball is small (r = {r:.0} px): move the camera closer or zoom in"
                ));
            }
        }
    }
    if let Some(s) = aim.shortest.as_ref().filter(|s| s.clipped > 0.0) {
        w.push(format!(
            "the sun (or a light) clips at the shortest stop, {}: {:.3} % of the ball; fit an ND filter \
             (ND {nd_hint:.1}) and add an ND stop (bracket.nd_stops)",
            s.label,
            100.0 * s.clipped
        ));
    }
    w
}

/// 8-bit RGB of a frame, scaled down by the smallest integer factor that
/// makes it at most `max_width` wide (box filter).
fn rgb8_scaled(frame: &Frame, max_width: u32) -> (u32, u32, Vec<u8>) {
    let k = frame.width.div_ceil(max_width.max(1)).max(1);
    let (w, h) = (frame.width / k, frame.height / k);
    let scale = 255.0 / frame.max_code().max(1) as f64 / (k * k) as f64;
    let mut out = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut s = 0u64;
                for j in 0..k {
                    for i in 0..k {
                        s += frame.at(x * k + i, y * k + j, c) as u64;
                    }
                }
                out.push((s as f64 * scale).round().min(255.0) as u8);
            }
        }
    }
    (w.max(1), h.max(1), out)
}

/// The frame as a JPEG at most `max_width` wide.
pub fn jpeg(frame: &Frame, max_width: u32, quality: u8) -> Result<Vec<u8>, Error> {
    let (w, h, rgb) = rgb8_scaled(frame, max_width);
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality)
        .encode(&rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::invalid("the preview's JPEG", e.to_string()))?;
    Ok(out)
}

/// Counts of every sample (all channels) in `bins` equal bins from code 0
/// to full scale.
pub fn histogram(frame: &Frame, bins: usize) -> Vec<u32> {
    let bins = bins.max(1);
    let max = frame.max_code().max(1) as usize;
    let mut h = vec![0u32; bins];
    for &v in &frame.pixels {
        h[(v as usize * bins / (max + 1)).min(bins - 1)] += 1;
    }
    h
}
