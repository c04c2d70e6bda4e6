//! The simulated camera's UVC controls: what `GET_CUR`/`MIN`/`MAX`/`RES`/
//! `DEF`/`INFO` return and what `SET_CUR` accepts, with the request error
//! codes a real camera gives.
//!
//! Source: UVC 1.1 §4.2 (control requests; wValue = selector << 8, wIndex =
//! entity << 8 | interface), §4.2.2.1 (camera terminal controls), §4.2.2.3
//! (processing unit controls), §4.2.1.2 (request error codes). A refused
//! request is a STALL; the host then reads `VC_REQUEST_ERROR_CODE_CONTROL`,
//! which `uvcvideo` turns into an errno (`uvc_query_ctrl`: 4 out of range →
//! `ERANGE`, 2 wrong state → `EILSEQ`, 6/7 → `EIO`).
//!
//! Ranges imitate a Logitech C920: exposure 3..=2047 × 100 µs, aperture
//! priority as the automatic mode; gain is 16 raw units per unit gain (the
//! simulator quantises gain to 1/16), up to the profile's `gain_max`.

use super::descriptors::{CAMERA_TERMINAL, PROCESSING_UNIT};

/// `SET_CUR`.
pub const SET_CUR: u8 = 0x01;
/// `GET_CUR`.
pub const GET_CUR: u8 = 0x81;
/// `GET_MIN`.
pub const GET_MIN: u8 = 0x82;
/// `GET_MAX`.
pub const GET_MAX: u8 = 0x83;
/// `GET_RES`.
pub const GET_RES: u8 = 0x84;
/// `GET_LEN`.
pub const GET_LEN: u8 = 0x85;
/// `GET_INFO`.
pub const GET_INFO: u8 = 0x86;
/// `GET_DEF`.
pub const GET_DEF: u8 = 0x87;

/// A UVC request error code (`bRequestErrorCode`, UVC 1.1 table 4-7).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum RequestError {
    /// The control cannot be written in the current mode (exposure while
    /// auto exposure is on).
    WrongState = 0x02,
    /// The value is outside `MIN..=MAX` (or not a supported menu entry).
    OutOfRange = 0x04,
    /// No such control on that entity.
    InvalidControl = 0x06,
    /// The request is not supported for the control.
    InvalidRequest = 0x07,
}

/// Auto-exposure mode bit: manual.
pub const AE_MANUAL: i32 = 0x01;
/// Auto-exposure mode bit: aperture priority (the camera picks the time).
pub const AE_APERTURE_PRIORITY: i32 = 0x08;
/// Raw gain units per unit linear gain.
pub const GAIN_RAW_PER_UNITY: i32 = 16;

/// One control: where it is, its size and range.
#[derive(Clone, Copy, Debug)]
pub struct ControlSpec {
    /// The `v4l2-ctl` name `uvcvideo` maps it to.
    pub name: &'static str,
    /// Entity id.
    pub entity: u8,
    /// Control selector.
    pub selector: u8,
    /// Bytes on the wire.
    pub size: usize,
    /// Signed (brightness) or unsigned.
    pub signed: bool,
    /// `GET_MIN`.
    pub min: i32,
    /// `GET_MAX`.
    pub max: i32,
    /// `GET_RES` (for the auto-exposure mode: the supported-modes bitmap).
    pub res: i32,
    /// `GET_DEF`.
    pub def: i32,
}

/// The control table: `gain_max` the profile's highest linear gain, the
/// exposure range in 100 µs units.
pub fn specs(gain_max: f64, exposure_min: i32, exposure_max: i32) -> Vec<ControlSpec> {
    let c = |name, entity, selector, size, signed, min, max, res, def| ControlSpec {
        name,
        entity,
        selector,
        size,
        signed,
        min,
        max,
        res,
        def,
    };
    let gain_max = (gain_max * f64::from(GAIN_RAW_PER_UNITY)).floor() as i32;
    let (ct, pu) = (CAMERA_TERMINAL, PROCESSING_UNIT);
    vec![
        c(
            "auto_exposure",
            ct,
            0x02,
            1,
            false,
            0,
            0xFF,
            AE_MANUAL | AE_APERTURE_PRIORITY,
            AE_APERTURE_PRIORITY,
        ),
        c("exposure_dynamic_framerate", ct, 0x03, 1, false, 0, 1, 1, 0),
        c(
            "exposure_time_absolute",
            ct,
            0x04,
            4,
            false,
            exposure_min,
            exposure_max,
            1,
            166.clamp(exposure_min, exposure_max),
        ),
        c("brightness", pu, 0x02, 2, true, -64, 64, 1, 0),
        c(
            "gain",
            pu,
            0x04,
            2,
            false,
            GAIN_RAW_PER_UNITY,
            gain_max,
            1,
            GAIN_RAW_PER_UNITY,
        ),
        c("power_line_frequency", pu, 0x05, 1, false, 0, 2, 1, 1),
        c("white_balance_temperature", pu, 0x0A, 2, false, 2000, 6500, 10, 4600),
        c("white_balance_automatic", pu, 0x0B, 1, false, 0, 1, 1, 1),
    ]
}

/// The controls' current values.
#[derive(Clone, Debug)]
pub struct ControlState {
    specs: Vec<ControlSpec>,
    values: Vec<i32>,
}

/// What a successful request did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The bytes a GET returns.
    Read(Vec<u8>),
    /// `SET_CUR` stored `value` in control `name`.
    Written {
        /// The control.
        name: &'static str,
        /// Its new value.
        value: i32,
    },
}

impl ControlState {
    /// Every control at its default.
    pub fn new(gain_max: f64, exposure_min: i32, exposure_max: i32) -> Self {
        let specs = specs(gain_max, exposure_min, exposure_max);
        let values = specs.iter().map(|s| s.def).collect();
        ControlState { specs, values }
    }

    /// The current value of control `name`.
    pub fn get(&self, name: &str) -> Option<i32> {
        let i = self.specs.iter().position(|s| s.name == name)?;
        Some(self.values[i])
    }

    /// Whether the camera is in manual exposure.
    pub fn manual_exposure(&self) -> bool {
        self.get("auto_exposure") == Some(AE_MANUAL)
    }

    /// Answers one class request to the camera terminal or processing unit.
    pub fn request(&mut self, request: u8, entity: u8, selector: u8, data: &[u8]) -> Result<Outcome, RequestError> {
        let i = self
            .specs
            .iter()
            .position(|s| s.entity == entity && s.selector == selector)
            .ok_or(RequestError::InvalidControl)?;
        let s = self.specs[i];
        let encode = |v: i32| v.to_le_bytes()[..s.size].to_vec();
        Ok(Outcome::Read(match request {
            GET_CUR => encode(self.values[i]),
            GET_MIN => encode(s.min),
            GET_MAX => encode(s.max),
            GET_RES => encode(s.res),
            GET_DEF => encode(s.def),
            // Supports GET and SET (D0, D1); exposure is disabled by the
            // automatic mode (D2) while that is on.
            GET_INFO => {
                let disabled = s.name == "exposure_time_absolute" && !self.manual_exposure();
                vec![0x03 | if disabled { 0x04 } else { 0 }]
            }
            SET_CUR => {
                if data.len() != s.size {
                    return Err(RequestError::InvalidRequest);
                }
                let mut raw = [0u8; 4];
                raw[..s.size].copy_from_slice(data);
                let v = match (s.size, s.signed) {
                    (1, _) => i32::from(raw[0]),
                    (2, true) => i32::from(i16::from_le_bytes([raw[0], raw[1]])),
                    (2, false) => i32::from(u16::from_le_bytes([raw[0], raw[1]])),
                    _ => i32::from_le_bytes(raw),
                };
                let in_range = if s.name == "auto_exposure" {
                    // A bitmap: exactly one supported mode bit.
                    v.count_ones() == 1 && v & s.res != 0
                } else {
                    (s.min..=s.max).contains(&v) && (v - s.min) % s.res == 0
                };
                if !in_range {
                    return Err(RequestError::OutOfRange);
                }
                if s.name == "exposure_time_absolute" && !self.manual_exposure() {
                    return Err(RequestError::WrongState);
                }
                self.values[i] = v;
                return Ok(Outcome::Written { name: s.name, value: v });
            }
            GET_LEN => return Err(RequestError::InvalidRequest),
            _ => return Err(RequestError::InvalidRequest),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exposure_set(c: &mut ControlState, units: u32) -> Result<Outcome, RequestError> {
        c.request(SET_CUR, CAMERA_TERMINAL, 0x04, &units.to_le_bytes())
    }

    #[test]
    fn exposure_needs_manual_mode_and_a_value_in_range() {
        let mut c = ControlState::new(8.0, 3, 2047);
        assert_eq!(exposure_set(&mut c, 100), Err(RequestError::WrongState));
        assert_eq!(
            c.request(SET_CUR, CAMERA_TERMINAL, 0x02, &[0x02]),
            Err(RequestError::OutOfRange),
            "auto mode 2 (full auto) is not offered"
        );
        c.request(SET_CUR, CAMERA_TERMINAL, 0x02, &[0x01]).unwrap();
        assert_eq!(
            exposure_set(&mut c, 100),
            Ok(Outcome::Written {
                name: "exposure_time_absolute",
                value: 100
            })
        );
        assert_eq!(exposure_set(&mut c, 2048), Err(RequestError::OutOfRange));
        assert_eq!(exposure_set(&mut c, 2), Err(RequestError::OutOfRange));
        assert_eq!(
            c.request(GET_CUR, CAMERA_TERMINAL, 0x04, &[]),
            Ok(Outcome::Read(100u32.to_le_bytes().to_vec()))
        );
        assert_eq!(
            c.request(SET_CUR, CAMERA_TERMINAL, 0x04, &[1, 0]),
            Err(RequestError::InvalidRequest),
            "wrong length"
        );
    }

    #[test]
    fn ranges_signs_and_unknown_controls() {
        let mut c = ControlState::new(8.0, 3, 2047);
        assert_eq!(
            c.request(GET_MIN, PROCESSING_UNIT, 0x02, &[]),
            Ok(Outcome::Read((-64i16).to_le_bytes().to_vec()))
        );
        c.request(SET_CUR, PROCESSING_UNIT, 0x02, &(-5i16).to_le_bytes())
            .unwrap();
        assert_eq!(c.get("brightness"), Some(-5));
        assert_eq!(
            c.request(GET_MAX, PROCESSING_UNIT, 0x04, &[]),
            Ok(Outcome::Read(128u16.to_le_bytes().to_vec()))
        );
        assert_eq!(
            c.request(SET_CUR, PROCESSING_UNIT, 0x0A, &4605u16.to_le_bytes()),
            Err(RequestError::OutOfRange),
            "off the 10 K step"
        );
        assert_eq!(
            c.request(GET_CUR, PROCESSING_UNIT, 0x07, &[]),
            Err(RequestError::InvalidControl)
        );
        assert_eq!(
            c.request(GET_INFO, CAMERA_TERMINAL, 0x04, &[]),
            Ok(Outcome::Read(vec![0x07]))
        );
    }
}
