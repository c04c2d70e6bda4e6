//! Units and their conversions at hardware boundaries.
//!
//! Exposure times are [`Duration`]s everywhere inside the crate. V4L2's
//! `exposure_time_absolute` control counts 100 µs units (UVC 1.5 §4.2.2.1.4),
//! so conversion happens here and only here.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// One V4L2 `exposure_time_absolute` unit: 100 µs.
pub const V4L2_EXPOSURE_UNIT: Duration = Duration::from_micros(100);

/// Converts a duration into V4L2 exposure units (100 µs), rounding to nearest.
pub fn v4l2_units_from_duration(d: Duration) -> i64 {
    ((d.as_nanos() + 50_000) / 100_000) as i64
}

/// The longest exposure on the 100 µs grid that fits in `d` (rounded down,
/// where [`quantize_100us`] rounds to nearest): what a camera holding its
/// frame rate can expose in one frame interval.
pub fn floor_100us(d: Duration) -> Duration {
    let q = quantize_100us(d);
    if q > d {
        q - Duration::from_micros(100)
    } else {
        q
    }
}

/// Converts V4L2 exposure units (100 µs) into a duration. Negative → zero.
pub fn duration_from_v4l2_units(units: i64) -> Duration {
    Duration::from_micros(units.max(0) as u64 * 100)
}

/// Quantises a duration to the 100 µs grid a UVC camera applies.
pub fn quantize_100us(d: Duration) -> Duration {
    duration_from_v4l2_units(v4l2_units_from_duration(d))
}

/// Transmission of a neutral-density filter of optical density `od`: 10^−OD.
pub fn nd_transmission(od: f64) -> f64 {
    10f64.powf(-od)
}

/// Formats an exposure the way photographers write it: `1/200 s`, `0.2 s`, `2 s`.
pub fn fmt_exposure(d: Duration) -> String {
    let s = d.as_secs_f64();
    if s <= 0.0 {
        return "0 s".into();
    }
    if s < 0.3 {
        let inv = 1.0 / s;
        if (inv - inv.round()).abs() < 0.02 * inv {
            return format!("1/{} s", inv.round() as u64);
        }
        return format!("{:.4} s", s);
    }
    format!("{} s", trim_float(s))
}

fn trim_float(x: f64) -> String {
    let s = format!("{x:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Parses an exposure written as `1/200`, `0.5`, `2`, `2s`, `1/30 s` or `500ms`.
pub fn parse_exposure(text: &str) -> Result<Duration, String> {
    let t = text.trim().trim_end_matches('s').trim_end_matches(' ');
    let (t, scale) = match t.strip_suffix("m") {
        Some(rest) => (rest.trim(), 1e-3),
        None => (t, 1.0),
    };
    let secs = if let Some((n, d)) = t.split_once('/') {
        let n: f64 = n.trim().parse().map_err(|_| format!("bad numerator in {text:?}"))?;
        let d: f64 = d.trim().parse().map_err(|_| format!("bad denominator in {text:?}"))?;
        n / d
    } else {
        t.parse::<f64>()
            .map_err(|_| format!("{text:?} is not an exposure (write 1/200, 0.5 or 2)"))?
    } * scale;
    if !secs.is_finite() || secs <= 0.0 {
        return Err(format!("exposure {text:?} must be a positive, finite time"));
    }
    if secs > 3600.0 {
        return Err(format!("exposure {text:?} is longer than an hour"));
    }
    Ok(Duration::from_secs_f64(secs))
}

/// The paper's stops (Agusanto et al. 2003, §3): 1/200, 1/100, 1/30, 1/2, 1 and 2 s at f/2.4.
pub fn paper_stops() -> Vec<Duration> {
    [1.0 / 200.0, 1.0 / 100.0, 1.0 / 30.0, 0.5, 1.0, 2.0]
        .iter()
        .map(|&s| Duration::from_secs_f64(s))
        .collect()
}

/// The sRGB transfer function's inverse (IEC 61966-2-1), code fraction →
/// linear: v ≤ 0.04045 ? v/12.92 : ((v + 0.055)/1.055)^2.4. What a webcam's
/// codes are assumed to follow when no measured response is given.
pub fn srgb_decode(v: f64) -> f64 {
    let v = v.clamp(0.0, 1.0);
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// The sRGB transfer function (IEC 61966-2-1), linear → code fraction:
/// x ≤ 0.0031308 ? 12.92·x : 1.055·x^(1/2.4) − 0.055; the inverse of
/// [`srgb_decode`].
pub fn srgb_encode(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.0031308 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// The paper's aperture.
pub const PAPER_F_NUMBER: f64 = 2.4;

/// UTC calendar fields of a system time: (year, month, day, hour, minute, second).
pub fn utc_fields(t: SystemTime) -> (i64, i64, i64, i64, i64, i64) {
    let secs = t.duration_since(UNIX_EPOCH).unwrap_or(Duration::ZERO).as_secs() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil-from-days (H. Hinnant, "chrono-Compatible Low-Level Date Algorithms").
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    (y, m, d, rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn v4l2_units_round_trip() {
        assert_eq!(v4l2_units_from_duration(Duration::from_millis(5)), 50);
        assert_eq!(v4l2_units_from_duration(Duration::from_secs_f64(1.0 / 30.0)), 333);
        assert_eq!(v4l2_units_from_duration(Duration::from_micros(149)), 1);
        assert_eq!(v4l2_units_from_duration(Duration::from_micros(150)), 2);
        assert_eq!(duration_from_v4l2_units(2047), Duration::from_micros(204_700));
        assert_eq!(duration_from_v4l2_units(-5), Duration::ZERO);
        for u in [1i64, 3, 333, 2047, 10000] {
            assert_eq!(v4l2_units_from_duration(duration_from_v4l2_units(u)), u);
        }
    }

    #[test]
    fn exposure_parse_and_format() {
        assert_eq!(parse_exposure("1/200").unwrap(), Duration::from_secs_f64(0.005));
        assert_eq!(parse_exposure("2 s").unwrap(), Duration::from_secs(2));
        assert_eq!(parse_exposure("500ms").unwrap(), Duration::from_millis(500));
        assert!(parse_exposure("0").is_err());
        assert!(parse_exposure("-1").is_err());
        assert!(parse_exposure("NaN").is_err());
        assert!(parse_exposure("1/0").is_err());
        assert_eq!(fmt_exposure(Duration::from_secs_f64(0.005)), "1/200 s");
        assert_eq!(fmt_exposure(Duration::from_secs(2)), "2 s");
        assert_eq!(fmt_exposure(Duration::from_millis(500)), "0.5 s");
    }

    #[test]
    fn nd_density() {
        assert!((nd_transmission(3.0) - 1e-3).abs() < 1e-15);
        assert_eq!(nd_transmission(0.0), 1.0);
    }
}
