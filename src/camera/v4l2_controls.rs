//! Pure mapping between lightprobe's units and V4L2 controls.
//!
//! In: the control descriptions a device reported ([`ControlDesc`]) and a
//! request in our units (exposure as a [`Duration`], gain as a linear factor,
//! mains frequency in Hz). Out: the ordered list of raw control writes
//! ([`ControlWrite`]) that [`super::V4l2Camera`] performs one at a time,
//! the [`CameraLimits`] derived from the ranges, or a typed error. No I/O.
//!
//! Sources: the V4L2 camera-control reference (`V4L2_CID_EXPOSURE_AUTO`,
//! `V4L2_CID_EXPOSURE_ABSOLUTE` in 100 µs units, `V4L2_CID_EXPOSURE_AUTO_PRIORITY`,
//! `V4L2_CID_POWER_LINE_FREQUENCY` menu 0/1/2), the UVC 1.5 spec §4.2.2.1, and
//! `v4l2-ctl`'s control naming (`name2var`). Control ids come from
//! `v4l::v4l_sys` (bindgen over `linux/videodev2.h`).
//!
//! Names are the ones current kernels give (what `v4l2-ctl -l` prints). Older
//! kernels called `auto_exposure` `exposure_auto`, `exposure_time_absolute`
//! `exposure_absolute` and `exposure_dynamic_framerate`
//! `exposure_auto_priority`; the ids are the same.

use std::time::Duration;

use v4l::control::{Description, MenuItem, Type};
use v4l::v4l_sys as sys;

use crate::camera::CameraLimits;
use crate::error::CameraError;
use crate::units::{duration_from_v4l2_units, fmt_exposure, v4l2_units_from_duration};

/// A V4L2 control id with the name we use for it in messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cid {
    /// `V4L2_CID_*` value.
    pub id: u32,
    /// `v4l2-ctl` name.
    pub name: &'static str,
}

const fn cid(id: u32, name: &'static str) -> Cid {
    Cid { id, name }
}

/// `V4L2_CID_EXPOSURE_AUTO` (menu; 1 = manual).
pub const AUTO_EXPOSURE: Cid = cid(sys::V4L2_CID_EXPOSURE_AUTO, "auto_exposure");
/// `V4L2_CID_EXPOSURE_ABSOLUTE`, in 100 µs units. UVC rejects writes (EACCES)
/// unless `auto_exposure` is manual. A Logitech C920 tops out at 2047 (0.2 s).
pub const EXPOSURE_ABSOLUTE: Cid = cid(sys::V4L2_CID_EXPOSURE_ABSOLUTE, "exposure_time_absolute");
/// `V4L2_CID_EXPOSURE_AUTO_PRIORITY`: 1 lets the frame rate drop for long
/// exposures; 0 holds the frame rate and clips the exposure to the interval.
pub const EXPOSURE_DYNAMIC_FRAMERATE: Cid = cid(
    sys::V4L2_CID_EXPOSURE_AUTO_PRIORITY,
    "exposure_dynamic_framerate",
);
/// `V4L2_CID_GAIN` (device units, see [`gain_to_raw`]).
pub const GAIN: Cid = cid(sys::V4L2_CID_GAIN, "gain");
/// `V4L2_CID_AUTOGAIN`. vivid ignores `gain` writes while this is 1.
pub const GAIN_AUTOMATIC: Cid = cid(sys::V4L2_CID_AUTOGAIN, "gain_automatic");
/// `V4L2_CID_AUTO_WHITE_BALANCE`.
pub const WHITE_BALANCE_AUTOMATIC: Cid =
    cid(sys::V4L2_CID_AUTO_WHITE_BALANCE, "white_balance_automatic");
/// `V4L2_CID_POWER_LINE_FREQUENCY` (menu: 0 off, 1 = 50 Hz, 2 = 60 Hz, 3 auto).
pub const POWER_LINE_FREQUENCY: Cid =
    cid(sys::V4L2_CID_POWER_LINE_FREQUENCY, "power_line_frequency");
/// `V4L2_CID_BRIGHTNESS`. On vivid this is what changes the pixels.
pub const BRIGHTNESS: Cid = cid(sys::V4L2_CID_BRIGHTNESS, "brightness");

/// `V4L2_EXPOSURE_MANUAL`, the `auto_exposure` menu value for manual mode.
pub const EXPOSURE_MANUAL: i64 = sys::v4l2_exposure_auto_type_V4L2_EXPOSURE_MANUAL as i64;

/// Kind of a control, as far as lightprobe cares.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ControlKind {
    /// Integer (32 or 64 bit).
    Integer,
    /// Boolean (0/1).
    Boolean,
    /// Menu; values are the indices in [`ControlDesc::menu`].
    Menu,
    /// Any other type (button, string, compound, class header): listed, never written.
    Other(String),
}

/// One control as the device describes it, plus its value when last read.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlDesc {
    /// `V4L2_CID_*` id.
    pub id: u32,
    /// Name as the driver reports it (`Exposure Time, Absolute`).
    pub name: String,
    /// The `v4l2-ctl` spelling of the name (`exposure_time_absolute`).
    pub ctl_name: String,
    /// Type.
    pub kind: ControlKind,
    /// Minimum, inclusive.
    pub min: i64,
    /// Maximum, inclusive.
    pub max: i64,
    /// Step.
    pub step: u64,
    /// Default value.
    pub default: i64,
    /// Current value, if it could be read.
    pub value: Option<i64>,
    /// Flagged read-only (or grabbed while streaming).
    pub read_only: bool,
    /// Flagged inactive (e.g. `exposure_time_absolute` while in auto mode).
    pub inactive: bool,
    /// Flagged disabled: the driver lists it but it does not exist.
    pub disabled: bool,
    /// Menu entries (value, label) for menu controls, as the device offers them.
    pub menu: Vec<(i64, String)>,
}

impl ControlDesc {
    /// Builds a description from what `v4l::Device::query_controls` returned.
    pub fn from_v4l(d: &Description, value: Option<i64>) -> Self {
        use v4l::control::Flags;
        let kind = match d.typ {
            Type::Integer | Type::Integer64 => ControlKind::Integer,
            Type::Boolean => ControlKind::Boolean,
            Type::Menu | Type::IntegerMenu => ControlKind::Menu,
            t => ControlKind::Other(format!("{t:?}")),
        };
        let menu = d.items.as_ref().map_or_else(Vec::new, |items| {
            items
                .iter()
                .map(|(i, item)| {
                    let label = match item {
                        MenuItem::Name(s) => s.clone(),
                        MenuItem::Value(v) => v.to_string(),
                    };
                    (i64::from(*i), label)
                })
                .collect()
        });
        ControlDesc {
            id: d.id,
            name: d.name.clone(),
            ctl_name: ctl_name(&d.name),
            kind,
            min: d.minimum,
            max: d.maximum,
            step: d.step,
            default: d.default,
            value,
            read_only: d.flags.intersects(Flags::READ_ONLY | Flags::GRABBED),
            inactive: d.flags.contains(Flags::INACTIVE),
            disabled: d.flags.contains(Flags::DISABLED),
            menu,
        }
    }

    /// Whether this is a value control (not a class header, button or compound).
    pub fn is_value(&self) -> bool {
        !matches!(self.kind, ControlKind::Other(_))
    }
}

/// `v4l2-ctl`'s spelling of a control name: lower case, runs of anything not
/// alphanumeric become one `_`, none at either end.
pub fn ctl_name(name: &str) -> String {
    let mut s = String::with_capacity(name.len());
    let mut pending = false;
    for c in name.chars() {
        if c.is_ascii_alphanumeric() {
            if pending {
                s.push('_');
            }
            pending = false;
            s.push(c.to_ascii_lowercase());
        } else if !s.is_empty() {
            pending = true;
        }
    }
    s
}

/// One raw control write, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ControlWrite {
    /// The control.
    pub control: Cid,
    /// Raw value.
    pub value: i64,
}

/// The control `cid`, if the device has it (and has not flagged it disabled).
pub fn find(controls: &[ControlDesc], cid: Cid) -> Option<&ControlDesc> {
    controls.iter().find(|c| c.id == cid.id && !c.disabled)
}

/// `ControlMissing` for `control`, listing what the device does offer.
pub fn missing(camera: &str, controls: &[ControlDesc], control: &str) -> CameraError {
    let names: Vec<&str> = controls
        .iter()
        .filter(|c| c.is_value() && !c.disabled)
        .map(|c| c.ctl_name.as_str())
        .collect();
    CameraError::ControlMissing {
        camera: camera.to_string(),
        control: control.to_string(),
        available: if names.is_empty() {
            "no controls".into()
        } else {
            names.join(", ")
        },
    }
}

/// Checks that `value` can be written to `desc`; `shown` is the value as the
/// user asked for it (for the message).
pub fn check_value(
    camera: &str,
    desc: &ControlDesc,
    value: i64,
    shown: &str,
) -> Result<(), CameraError> {
    if desc.read_only || !desc.is_value() {
        return Err(CameraError::Unsupported {
            camera: camera.to_string(),
            what: format!(
                "write control {} (it is read-only or not a value)",
                desc.ctl_name
            ),
        });
    }
    let in_menu = desc.menu.is_empty() || desc.menu.iter().any(|(v, _)| *v == value);
    if value < desc.min || value > desc.max || !in_menu {
        let offered: Vec<String> = desc
            .menu
            .iter()
            .map(|(v, l)| format!("{v} = {l}"))
            .collect();
        let max = if offered.is_empty() {
            desc.max.to_string()
        } else {
            format!("{} (menu: {})", desc.max, offered.join(", "))
        };
        return Err(CameraError::ControlOutOfRange {
            control: desc.ctl_name.clone(),
            value: shown.to_string(),
            min: desc.min.to_string(),
            max,
        });
    }
    Ok(())
}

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
        self.out.push(ControlWrite {
            control: cid,
            value,
        });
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
    let abs = find(controls, EXPOSURE_ABSOLUTE)
        .ok_or_else(|| missing(camera, controls, EXPOSURE_ABSOLUTE.name))?;
    // Beyond a day the unit count could overflow i64: out of range anyway.
    let units = if request > Duration::from_secs(86_400) {
        i64::MAX
    } else {
        v4l2_units_from_duration(request)
    };
    let max_units = abs.max.min(v4l2_units_from_duration(effective_max));
    if units < abs.min || units > max_units {
        let show = |u: i64| format!("{} ({u} units)", fmt_exposure(duration_from_v4l2_units(u)));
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
    let raw = gain_to_raw(gain, raw_per_unity, g.min, g.max).ok_or_else(|| {
        CameraError::ControlOutOfRange {
            control: GAIN.name.into(),
            value: format!("×{gain} (raw {:.1})", gain * raw_per_unity),
            min: format!("×{} (raw {})", raw_to_gain(g.min, raw_per_unity), g.min),
            max: format!("×{} (raw {})", raw_to_gain(g.max, raw_per_unity), g.max),
        }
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
    Ok(SetupPlan {
        writes: w.out,
        notes,
    })
}

/// Longest single-frame exposure: `device_max`, or, without dynamic frame
/// rate, the frame interval rounded down to the 100 µs grid if that is
/// shorter. Returns (max, whether the frame interval clipped it).
pub fn exposure_max(
    device_max: Duration,
    frame_interval: Duration,
    dynamic_framerate: bool,
) -> (Duration, bool) {
    if dynamic_framerate || frame_interval.is_zero() {
        return (device_max, false);
    }
    let mut units = v4l2_units_from_duration(frame_interval);
    if duration_from_v4l2_units(units) > frame_interval {
        units -= 1;
    }
    let fi = duration_from_v4l2_units(units);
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
    let (exposure_min, exposure_max, exposure_step, warning) = match find(
        controls,
        EXPOSURE_ABSOLUTE,
    ) {
        Some(abs) => {
            let device_max = duration_from_v4l2_units(abs.max);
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
            let step = duration_from_v4l2_units(i64::try_from(abs.step).unwrap_or(1).max(1));
            (duration_from_v4l2_units(abs.min), max, step, warning)
        }
        None => (
            frame_interval,
            frame_interval,
            duration_from_v4l2_units(1),
            None,
        ),
    };
    let (gain_min, gain_max) = find(controls, GAIN).map_or((1.0, 1.0), |g| {
        (
            raw_to_gain(g.min, raw_per_unity),
            raw_to_gain(g.max, raw_per_unity),
        )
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

#[cfg(test)]
mod tests {
    use super::*;

    fn ctl(cid: Cid, min: i64, max: i64, default: i64, value: Option<i64>) -> ControlDesc {
        ControlDesc {
            id: cid.id,
            name: cid.name.into(),
            ctl_name: cid.name.into(),
            kind: ControlKind::Integer,
            min,
            max,
            step: 1,
            default,
            value,
            read_only: false,
            inactive: false,
            disabled: false,
            menu: Vec::new(),
        }
    }

    fn menu(cid: Cid, items: &[(i64, &str)], value: i64) -> ControlDesc {
        let (min, max) = (items[0].0, items[items.len() - 1].0);
        let mut c = ctl(cid, min, max, value, Some(value));
        c.kind = ControlKind::Menu;
        c.menu = items.iter().map(|(v, l)| (*v, l.to_string())).collect();
        c
    }

    /// A Logitech C920 as the kernel describes it (auto exposure on).
    fn c920(dynamic: i64) -> Vec<ControlDesc> {
        vec![
            ctl(BRIGHTNESS, 0, 255, 128, Some(128)),
            ctl(WHITE_BALANCE_AUTOMATIC, 0, 1, 1, Some(1)),
            ctl(GAIN, 0, 255, 0, Some(0)),
            menu(
                POWER_LINE_FREQUENCY,
                &[(0, "Disabled"), (1, "50 Hz"), (2, "60 Hz")],
                2,
            ),
            menu(
                AUTO_EXPOSURE,
                &[(1, "Manual Mode"), (3, "Aperture Priority Mode")],
                3,
            ),
            ctl(EXPOSURE_ABSOLUTE, 3, 2047, 250, Some(250)),
            ctl(EXPOSURE_DYNAMIC_FRAMERATE, 0, 1, 0, Some(dynamic)),
        ]
    }

    /// vivid: no exposure control; gain only matters with gain_automatic = 0.
    fn vivid() -> Vec<ControlDesc> {
        vec![
            ctl(BRIGHTNESS, 0, 255, 128, Some(128)),
            ctl(GAIN, 0, 255, 100, Some(100)),
            ctl(GAIN_AUTOMATIC, 0, 1, 1, Some(1)),
        ]
    }

    fn ids(w: &[ControlWrite]) -> Vec<(u32, i64)> {
        w.iter().map(|w| (w.control.id, w.value)).collect()
    }

    const MS: fn(u64) -> Duration = Duration::from_millis;
    const US: fn(u64) -> Duration = Duration::from_micros;

    #[test]
    fn names_follow_v4l2_ctl() {
        assert_eq!(
            ctl_name("Exposure Time, Absolute"),
            "exposure_time_absolute"
        );
        assert_eq!(
            ctl_name("White Balance, Automatic"),
            "white_balance_automatic"
        );
        assert_eq!(ctl_name("  Gain, Automatic "), "gain_automatic");
        assert_eq!(ctl_name("Exposure (Absolute)"), "exposure_absolute");
    }

    #[test]
    fn manual_mode_is_written_before_the_exposure() {
        let c = c920(0);
        let w = plan_exposure("c", &c, MS(5), MS(204)).unwrap();
        let want = [
            (AUTO_EXPOSURE.id, EXPOSURE_MANUAL),
            (EXPOSURE_ABSOLUTE.id, 50),
        ];
        assert_eq!(ids(&w), want);
        assert_eq!(EXPOSURE_MANUAL, 1);
        // Without an auto-exposure control only the absolute value is written.
        let w = plan_exposure("c", &c[5..6], MS(5), MS(204)).unwrap();
        assert_eq!(ids(&w), [(EXPOSURE_ABSOLUTE.id, 50)]);
    }

    #[test]
    fn exposure_rounds_to_100us_units() {
        let c = c920(0);
        let max = duration_from_v4l2_units(2047);
        let units = |d| plan_exposure("c", &c, d, max).unwrap()[1].value;
        assert_eq!(units(US(300)), 3);
        assert_eq!(units(US(5040)), 50);
        assert_eq!(units(US(5050)), 51);
        assert_eq!(units(Duration::from_secs_f64(1.0 / 30.0)), 333);
        assert_eq!(units(US(204_700)), 2047);
    }

    #[test]
    fn exposure_outside_the_range_is_an_error_not_a_clamp() {
        let c = c920(1);
        let max = duration_from_v4l2_units(2047);
        let e = plan_exposure("c", &c, MS(500), max).unwrap_err();
        assert!(
            matches!(&e, CameraError::ControlOutOfRange { control, value, max, .. }
            if control == "exposure_time_absolute" && value.contains("5000 units")
               && max.contains("2047 units")),
            "{e}"
        );
        let e = plan_exposure("c", &c, US(140), max).unwrap_err(); // 1 unit < 3
        assert!(
            matches!(&e, CameraError::ControlOutOfRange { min, .. } if min.contains("3 units"))
        );
        // Clipped to a 1/30 s frame interval: 0.1 s is within the device range
        // but not within what a frame can hold.
        let e = plan_exposure("c", &c, MS(100), US(33_300)).unwrap_err();
        assert!(e.to_string().contains("frame interval"), "{e}");
        assert!(plan_exposure("c", &c, US(33_300), US(33_300)).is_ok());
        assert!(plan_exposure("c", &c, Duration::MAX, max).is_err());
    }

    #[test]
    fn missing_exposure_lists_what_the_camera_has() {
        let e = plan_exposure("vivid0", &vivid(), MS(5), MS(200)).unwrap_err();
        match e {
            CameraError::ControlMissing {
                camera,
                control,
                available,
            } => {
                assert_eq!(camera, "vivid0");
                assert_eq!(control, "exposure_time_absolute");
                assert_eq!(available, "brightness, gain, gain_automatic");
            }
            e => panic!("wrong error {e}"),
        }
        let e = plan_gain("x", &[], 1.0, 1.0).unwrap_err();
        assert!(
            matches!(e, CameraError::ControlMissing { available, .. } if available == "no controls")
        );
    }

    #[test]
    fn gain_maps_linearly_and_checks_the_range() {
        assert_eq!(gain_to_raw(2.0, 16.0, 0, 255), Some(32));
        assert_eq!(gain_to_raw(15.96, 16.0, 0, 255), Some(255)); // 255.36: rounding clamped
        assert_eq!(gain_to_raw(16.0, 16.0, 0, 255), None); // 256
        assert_eq!(gain_to_raw(0.5, 16.0, 16, 255), None); // 8 < 16
        assert_eq!(gain_to_raw(f64::NAN, 16.0, 0, 255), None);
        assert_eq!(gain_to_raw(-0.01, 16.0, 0, 255), None);
        assert_eq!(raw_to_gain(32, 16.0), 2.0);
        assert_eq!(unity_raw(Some(16.0), Some(100)), Some(16.0));
        assert_eq!(unity_raw(None, Some(100)), Some(100.0));
        assert_eq!(unity_raw(None, Some(0)), Some(1.0)); // C920 defaults gain to 0
        assert_eq!(unity_raw(Some(0.0), None), None);
        assert_eq!(unity_raw(Some(f64::NAN), None), None);
    }

    #[test]
    fn auto_gain_is_turned_off_before_gain() {
        let w = plan_gain("v", &vivid(), 1.5, 100.0).unwrap();
        assert_eq!(ids(&w), [(GAIN_AUTOMATIC.id, 0), (GAIN.id, 150)]);
        let w = plan_gain("c", &c920(0), 4.0, 16.0).unwrap();
        assert_eq!(ids(&w), [(GAIN.id, 64)]);
        let e = plan_gain("v", &vivid(), 3.0, 100.0).unwrap_err();
        assert!(
            matches!(&e, CameraError::ControlOutOfRange { control, max, .. }
            if control == "gain" && max.contains("raw 255")),
            "{e}"
        );
    }

    #[test]
    fn power_line_menu() {
        assert_eq!(power_line_menu_value(0), Some(0));
        assert_eq!(power_line_menu_value(50), Some(1));
        assert_eq!(power_line_menu_value(60), Some(2));
        assert_eq!(power_line_menu_value(55), None);
        let e = plan_setup("c", &c920(0), Some(55), None).unwrap_err();
        assert!(e.to_string().contains("55 Hz"), "{e}");
        // A camera whose menu lacks "Disabled".
        let c = [menu(POWER_LINE_FREQUENCY, &[(1, "50 Hz"), (2, "60 Hz")], 1)];
        let e = plan_setup("c", &c, Some(0), None).unwrap_err();
        assert!(
            matches!(&e, CameraError::ControlOutOfRange { max, .. } if max.contains("2 = 60 Hz"))
        );
    }

    #[test]
    fn setup_order_and_notes() {
        let p = plan_setup("c", &c920(0), Some(50), Some(true)).unwrap();
        let want = [
            (AUTO_EXPOSURE.id, 1),
            (EXPOSURE_DYNAMIC_FRAMERATE.id, 1),
            (POWER_LINE_FREQUENCY.id, 1),
            (WHITE_BALANCE_AUTOMATIC.id, 0),
        ];
        assert_eq!(ids(&p.writes), want);
        assert!(p.notes.is_empty());
        let p = plan_setup("v", &vivid(), Some(60), Some(false)).unwrap();
        assert_eq!(ids(&p.writes), [(GAIN_AUTOMATIC.id, 0)]);
        assert_eq!(p.notes.len(), 2, "{:?}", p.notes);
        let p = plan_setup("c", &c920(0), None, None).unwrap();
        assert_eq!(p.writes.len(), 2); // manual exposure, AWB off
    }

    #[test]
    fn exposure_max_and_dynamic_framerate() {
        let c920_max = duration_from_v4l2_units(2047);
        let fi30 = Duration::from_secs_f64(1.0 / 30.0);
        assert_eq!(exposure_max(c920_max, fi30, false), (US(33_300), true));
        assert_eq!(exposure_max(c920_max, fi30, true), (c920_max, false));
        assert_eq!(exposure_max(c920_max, MS(500), false), (c920_max, false));
        // 1/15 s = 666.7 units: rounded down, never above the interval.
        let fi15 = Duration::from_secs_f64(1.0 / 15.0);
        assert_eq!(exposure_max(c920_max, fi15, false), (US(66_600), true));
    }

    #[test]
    fn limits_from_controls() {
        let fi = Duration::from_secs_f64(1.0 / 30.0);
        let (l, warn) = limits(&c920(0), fi, 1.0, false);
        assert_eq!((l.exposure_min, l.exposure_max), (US(300), US(33_300)));
        assert_eq!(l.exposure_step, US(100));
        assert_eq!((l.gain_min, l.gain_max), (0.0, 255.0));
        assert!(warn.is_some_and(|w| w.contains("frame interval")));
        let (l, warn) = limits(&c920(1), fi, 1.0, true);
        assert_eq!(l.exposure_max, US(204_700));
        assert!(warn.is_none() && l.nd_available);
        let (l, _) = limits(&vivid(), fi, 100.0, false);
        assert_eq!(
            (l.exposure_min, l.exposure_max, l.frame_interval),
            (fi, fi, fi)
        );
        assert_eq!((l.gain_min, l.gain_max), (0.0, 2.55));
    }

    #[test]
    fn descriptions_from_v4l() {
        use v4l::control::Flags;
        let d = Description {
            id: AUTO_EXPOSURE.id,
            typ: Type::Menu,
            name: "Auto Exposure".into(),
            minimum: 0,
            maximum: 3,
            step: 1,
            default: 3,
            flags: Flags::from(0x10),
            items: Some(vec![
                (1, MenuItem::Name("Manual Mode".into())),
                (3, MenuItem::Name("Aperture Priority Mode".into())),
            ]),
        };
        let c = ControlDesc::from_v4l(&d, Some(3));
        assert_eq!(
            (c.ctl_name.as_str(), c.kind.clone()),
            ("auto_exposure", ControlKind::Menu)
        );
        assert!(c.inactive && !c.read_only && !c.disabled);
        assert_eq!(c.menu[0], (1, "Manual Mode".to_string()));
        // 2 is within 0..=3 but not offered by the menu.
        let e = check_value("c", &c, 2, "2").unwrap_err();
        assert!(e.to_string().contains("1 = Manual Mode"), "{e}");
        assert!(check_value("c", &c, 1, "1").is_ok());
        let ro = ControlDesc {
            read_only: true,
            ..c.clone()
        };
        assert!(matches!(
            check_value("c", &ro, 1, "1"),
            Err(CameraError::Unsupported { .. })
        ));
        let button = ControlDesc::from_v4l(
            &Description {
                typ: Type::Button,
                items: None,
                ..d
            },
            None,
        );
        assert!(!button.is_value());
    }
}
