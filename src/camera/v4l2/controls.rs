//! Pure mapping between lightprobe's units and V4L2 controls.
//!
//! In: the control descriptions a device reported ([`ControlDesc`]) and a
//! request in our units (exposure as a [`Duration`], gain as a linear factor,
//! mains frequency in Hz). Out: the ordered list of raw control writes
//! ([`ControlWrite`]) that [`super::V4l2Camera`] performs one at a time,
//! the [`CameraLimits`](crate::camera::CameraLimits) derived from the ranges,
//! or a typed error. No I/O.
//!
//! This file holds the control ids and descriptions and the value checks; the
//! write plans and limits ([`plan_exposure`], [`plan_gain`], [`plan_setup`],
//! [`limits`]) are in `controls/plan.rs`, re-exported here.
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

use crate::error::CameraError;
use crate::units::duration_from_v4l2_units;

mod plan;

pub use self::plan::*;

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
pub const EXPOSURE_DYNAMIC_FRAMERATE: Cid = cid(sys::V4L2_CID_EXPOSURE_AUTO_PRIORITY, "exposure_dynamic_framerate");
/// `V4L2_CID_GAIN` (device units, see [`gain_to_raw`]).
pub const GAIN: Cid = cid(sys::V4L2_CID_GAIN, "gain");
/// `V4L2_CID_AUTOGAIN`. vivid ignores `gain` writes while this is 1.
pub const GAIN_AUTOMATIC: Cid = cid(sys::V4L2_CID_AUTOGAIN, "gain_automatic");
/// `V4L2_CID_AUTO_WHITE_BALANCE`.
pub const WHITE_BALANCE_AUTOMATIC: Cid = cid(sys::V4L2_CID_AUTO_WHITE_BALANCE, "white_balance_automatic");
/// `V4L2_CID_POWER_LINE_FREQUENCY` (menu: 0 off, 1 = 50 Hz, 2 = 60 Hz, 3 auto).
pub const POWER_LINE_FREQUENCY: Cid = cid(sys::V4L2_CID_POWER_LINE_FREQUENCY, "power_line_frequency");
/// `V4L2_CID_BRIGHTNESS`. On vivid this is what changes the pixels.
pub const BRIGHTNESS: Cid = cid(sys::V4L2_CID_BRIGHTNESS, "brightness");

/// `V4L2_EXPOSURE_MANUAL`, the `auto_exposure` menu value for manual mode.
pub const EXPOSURE_MANUAL: i64 = sys::v4l2_exposure_auto_type_V4L2_EXPOSURE_MANUAL as i64;

/// Longest exposure we model: one day, in 100 µs units. Device values beyond
/// it are clamped so that no device input can overflow a [`Duration`].
pub const MAX_EXPOSURE_UNITS: i64 = 864_000_000;

/// Exposure for a V4L2 `exposure_time_absolute` value (100 µs units),
/// clamped to `0..=MAX_EXPOSURE_UNITS`.
pub fn exposure_from_units(units: i64) -> Duration {
    duration_from_v4l2_units(units.clamp(0, MAX_EXPOSURE_UNITS))
}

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
pub fn check_value(camera: &str, desc: &ControlDesc, value: i64, shown: &str) -> Result<(), CameraError> {
    if desc.read_only || !desc.is_value() {
        return Err(CameraError::Unsupported {
            camera: camera.to_string(),
            what: format!("write control {} (it is read-only or not a value)", desc.ctl_name),
        });
    }
    let in_menu = desc.menu.is_empty() || desc.menu.iter().any(|(v, _)| *v == value);
    if value < desc.min || value > desc.max || !in_menu {
        let offered: Vec<String> = desc.menu.iter().map(|(v, l)| format!("{v} = {l}")).collect();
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

#[cfg(test)]
mod tests;
