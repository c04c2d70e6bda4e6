//! Control write plans and camera limits, from the control descriptions.
//!
//! In: the [`ControlDesc`]s a device reported and a request in our units
//! (exposure as a [`Duration`], linear gain, mains frequency in Hz). Out: the
//! ordered [`ControlWrite`]s that set it (manual modes strictly before the
//! values they unlock), each checked against the device's range, or a typed
//! error; and the [`CameraLimits`] the ranges and frame interval allow. No
//! I/O. Re-exported from [`super`] (`camera::v4l2::controls`).
//!
//! Sources: the V4L2 camera-control reference (`V4L2_CID_EXPOSURE_ABSOLUTE`
//! in 100 µs units, `V4L2_CID_EXPOSURE_AUTO_PRIORITY`,
//! `V4L2_CID_POWER_LINE_FREQUENCY` menu 0/1/2) and the UVC 1.5 spec §4.2.2.1.

use std::time::Duration;

use super::{
    check_value, exposure_from_units, find, missing, Cid, ControlDesc, ControlWrite, AUTO_EXPOSURE, EXPOSURE_ABSOLUTE,
    EXPOSURE_DYNAMIC_FRAMERATE, EXPOSURE_MANUAL, GAIN, GAIN_AUTOMATIC, POWER_LINE_FREQUENCY, WHITE_BALANCE_AUTOMATIC,
};
use crate::camera::CameraLimits;
use crate::error::CameraError;
use crate::units::{fmt_exposure, v4l2_units_from_duration};

/// Builds an ordered write list, checking each value against the device.
struct Writes<'a> {
    camera: &'a str,
    controls: &'a [ControlDesc],
    out: Vec<ControlWrite>,
}

impl<'a> Writes<'a> {
    fn new(camera: &'a str, controls: &'a [ControlDesc]) -> Self {
        Writes {
            camera,
            controls,
            out: Vec::new(),
        }
    }

    /// Adds `cid = value` if the device has `cid`; returns whether it does.
    fn put(&mut self, cid: Cid, value: i64) -> Result<bool, CameraError> {
        let Some(desc) = find(self.controls, cid) else {
            return Ok(false);
        };
        check_value(self.camera, desc, value, &value.to_string())?;
        self.out.push(ControlWrite { control: cid, value });
        Ok(true)
    }
}

/// Writes that set a manual exposure: `auto_exposure = 1` (if the control
/// exists) strictly before `exposure_time_absolute`, since UVC refuses the
/// absolute write in auto mode.
///
/// `effective_max` is [`CameraLimits::exposure_max`] (see [`exposure_max`]).
/// A request outside `device min ..= effective_max`, after rounding to the
/// 100 µs grid, is `ControlOutOfRange`: clamping is the bracket planner's job.
pub fn plan_exposure(
    camera: &str,
    controls: &[ControlDesc],
    request: Duration,
    effective_max: Duration,
) -> Result<Vec<ControlWrite>, CameraError> {
    let abs = find(controls, EXPOSURE_ABSOLUTE).ok_or_else(|| missing(camera, controls, EXPOSURE_ABSOLUTE.name))?;
    // Beyond a day the unit count could overflow: out of range anyway.
    let units = v4l2_units_from_duration(request.min(Duration::from_secs(86_401)));
    let max_units = abs.max.min(v4l2_units_from_duration(effective_max));
    if units < abs.min || units > max_units {
        let show = |u: i64| format!("{} ({u} units)", fmt_exposure(exposure_from_units(u)));
        let mut max = show(max_units);
        if max_units < abs.max {
            max += ", the frame interval; set dynamic_framerate = true for longer";
        }
        return Err(CameraError::ControlOutOfRange {
            control: EXPOSURE_ABSOLUTE.name.into(),
            value: show(units),
            min: show(abs.min),
            max,
        });
    }
    let mut w = Writes::new(camera, controls);
    w.put(AUTO_EXPOSURE, EXPOSURE_MANUAL)?;
    w.put(EXPOSURE_ABSOLUTE, units)?;
    Ok(w.out)
}

/// Raw `gain` for a linear gain.
///
/// **Assumption:** the raw control is proportional to the linear gain, with
/// `raw_per_unity` raw units at gain 1 (`raw = gain × raw_per_unity`). UVC
/// leaves the gain unit to the vendor, so this must be measured per camera
/// model (the profile). A request more than half a raw step outside
/// `min..=max` is `ControlOutOfRange`; within that, rounding is clamped.
pub fn gain_to_raw(gain: f64, raw_per_unity: f64, min: i64, max: i64) -> Option<i64> {
    let raw = gain * raw_per_unity;
    if !raw.is_finite() || gain < 0.0 || raw < min as f64 - 0.5 || raw > max as f64 + 0.5 {
        return None;
    }
    Some((raw.round() as i64).clamp(min, max))
}

/// Linear gain for a raw `gain` value (inverse of [`gain_to_raw`]).
pub fn raw_to_gain(raw: i64, raw_per_unity: f64) -> f64 {
    raw as f64 / raw_per_unity
}

/// Raw units at gain 1: the configured value, else the control's default
/// (drivers usually default to unity), else 1. `None` if the configured value
/// is not a positive, finite number.
pub fn unity_raw(configured: Option<f64>, gain_default: Option<i64>) -> Option<f64> {
    match configured {
        Some(k) if k.is_finite() && k > 0.0 => Some(k),
        Some(_) => None,
        None => Some(gain_default.filter(|&d| d > 0).map_or(1.0, |d| d as f64)),
    }
}

/// Writes that set a linear gain: `gain_automatic = 0` (if present) before
/// `gain`, because gain writes are ignored while auto gain is on.
pub fn plan_gain(
    camera: &str,
    controls: &[ControlDesc],
    gain: f64,
    raw_per_unity: f64,
) -> Result<Vec<ControlWrite>, CameraError> {
    let g = find(controls, GAIN).ok_or_else(|| missing(camera, controls, GAIN.name))?;
    let raw = gain_to_raw(gain, raw_per_unity, g.min, g.max).ok_or_else(|| CameraError::ControlOutOfRange {
        control: GAIN.name.into(),
        value: format!("×{gain} (raw {:.1})", gain * raw_per_unity),
        min: format!("×{} (raw {})", raw_to_gain(g.min, raw_per_unity), g.min),
        max: format!("×{} (raw {})", raw_to_gain(g.max, raw_per_unity), g.max),
    })?;
    let mut w = Writes::new(camera, controls);
    w.put(GAIN_AUTOMATIC, 0)?;
    w.put(GAIN, raw)?;
    Ok(w.out)
}

/// `power_line_frequency` menu value for a mains frequency: 0 Hz → 0
/// (disabled), 50 → 1, 60 → 2; anything else → `None`.
pub fn power_line_menu_value(hz: u32) -> Option<i64> {
    match hz {
        0 => Some(0),
        50 => Some(1),
        60 => Some(2),
        _ => None,
    }
}

/// What [`plan_setup`] decided: the writes, in order, and notes to log.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SetupPlan {
    /// Writes, in order.
    pub writes: Vec<ControlWrite>,
    /// Requested settings the device cannot take (logged as warnings).
    pub notes: Vec<String>,
}

/// Writes done once at open, in this order: manual exposure, dynamic frame
/// rate (if requested), mains frequency (if requested), auto white balance
/// off, auto gain off. Each only where the control exists; a requested one
/// that is missing becomes a note.
pub fn plan_setup(
    camera: &str,
    controls: &[ControlDesc],
    power_line_hz: Option<u32>,
    dynamic_framerate: Option<bool>,
) -> Result<SetupPlan, CameraError> {
    let mut w = Writes::new(camera, controls);
    let mut notes = Vec::new();
    w.put(AUTO_EXPOSURE, EXPOSURE_MANUAL)?;
    if let Some(on) = dynamic_framerate {
        if !w.put(EXPOSURE_DYNAMIC_FRAMERATE, i64::from(on))? {
            notes.push("camera has no exposure_dynamic_framerate; frame rate left as is".into());
        }
    }
    if let Some(hz) = power_line_hz {
        let value = power_line_menu_value(hz).ok_or_else(|| CameraError::Unsupported {
            camera: camera.to_string(),
            what: format!("set power_line_frequency to {hz} Hz (use 0 = off, 50 or 60)"),
        })?;
        if !w.put(POWER_LINE_FREQUENCY, value)? {
            notes.push("camera has no power_line_frequency; mains flicker is not filtered".into());
        }
    }
    w.put(WHITE_BALANCE_AUTOMATIC, 0)?;
    w.put(GAIN_AUTOMATIC, 0)?;
    Ok(SetupPlan { writes: w.out, notes })
}

/// Longest single-frame exposure: `device_max`, or, without dynamic frame
/// rate, the frame interval rounded down to the 100 µs grid if that is
/// shorter. Returns (max, whether the frame interval clipped it).
pub fn exposure_max(device_max: Duration, frame_interval: Duration, dynamic_framerate: bool) -> (Duration, bool) {
    if dynamic_framerate || frame_interval.is_zero() {
        return (device_max, false);
    }
    let fi = crate::units::floor_100us(frame_interval);
    if fi < device_max {
        (fi, true)
    } else {
        (device_max, false)
    }
}

/// Camera limits from the control ranges (read once at open: UVC caches them).
///
/// Without an exposure control (vivid) the exposure is fixed and unknown;
/// min = max = the frame interval. Without a gain control, gain is 1..=1.
/// The returned warning says when the frame interval clips the exposure.
pub fn limits(
    controls: &[ControlDesc],
    frame_interval: Duration,
    raw_per_unity: f64,
    nd_available: bool,
) -> (CameraLimits, Option<String>) {
    let dynamic = find(controls, EXPOSURE_DYNAMIC_FRAMERATE)
        .and_then(|c| c.value)
        .is_some_and(|v| v != 0);
    let (exposure_min, exposure_max, exposure_step, warning) = match find(controls, EXPOSURE_ABSOLUTE) {
        Some(abs) => {
            let device_max = exposure_from_units(abs.max);
            let (max, clipped) = exposure_max(device_max, frame_interval, dynamic);
            let warning = clipped.then(|| {
                format!(
                    "exposure clipped to the frame interval: {} instead of the device's {} ({} is off); \
                     longer stops will be stacked",
                    fmt_exposure(max),
                    fmt_exposure(device_max),
                    EXPOSURE_DYNAMIC_FRAMERATE.name
                )
            });
            let step = exposure_from_units(i64::try_from(abs.step).unwrap_or(1).max(1));
            (exposure_from_units(abs.min), max, step, warning)
        }
        None => (frame_interval, frame_interval, exposure_from_units(1), None),
    };
    let (gain_min, gain_max) = find(controls, GAIN).map_or((1.0, 1.0), |g| {
        (raw_to_gain(g.min, raw_per_unity), raw_to_gain(g.max, raw_per_unity))
    });
    let limits = CameraLimits {
        exposure_min,
        exposure_max,
        exposure_step,
        gain_min,
        gain_max,
        frame_interval,
        nd_available,
    };
    (limits, warning)
}
