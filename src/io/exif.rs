//! A minimal EXIF writer, and a reader for the exposure a camera recorded.
//!
//! In (writer): an [`ExifRecord`] — make, model, exposure time, f-number,
//! ISO, capture date. Out: a TIFF blob ([`build_exif`]: little-endian header,
//! IFD0 with `Make` (0x010F), `Model` (0x0110) and the Exif IFD pointer
//! (0x8769); the Exif IFD with `ExposureTime` (0x829A, RATIONAL), `FNumber`
//! (0x829D, RATIONAL), `PhotographicSensitivity` (0x8827, SHORT),
//! `ExifVersion` (0x9000), `DateTimeOriginal` (0x9003) and optionally
//! `SubSecTimeOriginal` (0x9291)), embedded in a JPEG ([`embed_in_jpeg`]: an
//! APP1 `Exif\0\0` segment right after SOI) or a PNG ([`encode_png_with_exif`]:
//! an `eXIf` chunk before IDAT, PNG 1.5 / "Extensions to the PNG 1.2
//! specification" v1.5.0).
//!
//! In (reader): a JPEG or PNG file or its bytes. Out:
//! [`ReportedExposure`] through the `exif` crate (kamadak-exif 0.6). A file
//! without EXIF, or whose EXIF has no `ExposureTime`, is
//! [`Error::BadInput`] naming the file and what is missing; truncated or
//! corrupt files are errors too, never panics.
//!
//! Exposure times are written as photographers read them: 1/200 s as `1/200`,
//! 2 s as `2/1`, and anything else as a rational exact to 1 µs
//! ([`exposure_rational`]).
//!
//! Sources: EXIF 2.32 (CIPA DC-008-2019) §4.6; TIFF 6.0 §2 (IFD layout, word
//! alignment of value offsets).

use std::path::Path;
use std::time::{Duration, SystemTime};

use crate::error::Error;
use crate::image::ReportedExposure;

const ASCII: u16 = 2;
const SHORT: u16 = 3;
const LONG: u16 = 4;
const RATIONAL: u16 = 5;
const UNDEFINED: u16 = 7;

/// What [`build_exif`] records.
#[derive(Clone, Debug, PartialEq)]
pub struct ExifRecord {
    /// `Make`.
    pub make: String,
    /// `Model`.
    pub model: String,
    /// `ExposureTime`.
    pub exposure: Duration,
    /// `FNumber`.
    pub f_number: Option<f64>,
    /// `PhotographicSensitivity` (clamped to 65535).
    pub iso: Option<u32>,
    /// `DateTimeOriginal`, `YYYY:MM:DD HH:MM:SS` (see [`exif_datetime`]).
    pub date_time_original: Option<String>,
    /// `SubSecTimeOriginal`, decimal digits of the second's fraction.
    pub sub_sec: Option<String>,
}

/// `ExposureTime` as a rational exact to 1 µs: whole seconds as `n/1`,
/// 1/N s (to the µs) as `1/N`, otherwise µs/10⁶ reduced.
pub fn exposure_rational(d: Duration) -> (u32, u32) {
    let us = (d.as_nanos() + 500) / 1000;
    if us == 0 {
        return (0, 1);
    }
    if us.is_multiple_of(1_000_000) {
        return (u32::try_from(us / 1_000_000).unwrap_or(u32::MAX), 1);
    }
    let n = (1e6 / us as f64).round() as u128;
    if (2..=u32::MAX as u128).contains(&n) && (1_000_000 + n / 2) / n == us {
        return (1, n as u32);
    }
    let g = gcd(us, 1_000_000);
    match u32::try_from(us / g) {
        Ok(num) => (num, (1_000_000 / g) as u32),
        Err(_) => (u32::try_from((us + 500_000) / 1_000_000).unwrap_or(u32::MAX), 1),
    }
}

/// The duration a rational `ExposureTime` reads back as (whole
/// nanoseconds, truncated); `None` for a zero denominator.
pub fn rational_duration(num: u32, denom: u32) -> Option<Duration> {
    if denom == 0 {
        return None;
    }
    let nanos = u128::from(num) * 1_000_000_000 / u128::from(denom);
    Some(Duration::from_nanos(u64::try_from(nanos).unwrap_or(u64::MAX)))
}

fn gcd(mut a: u128, mut b: u128) -> u128 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// `DateTimeOriginal` and `SubSecTimeOriginal` (milliseconds) for `t`, in UTC.
pub fn exif_datetime(t: SystemTime) -> (String, String) {
    let (year, month, day, h, m, s) = crate::units::utc_fields(t);
    let millis = t
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap_or_default()
        .subsec_millis();
    (
        format!("{year:04}:{month:02}:{day:02} {h:02}:{m:02}:{s:02}"),
        format!("{millis:03}"),
    )
}

struct Entry {
    tag: u16,
    typ: u16,
    count: u32,
    data: Vec<u8>,
}

fn ascii(tag: u16, s: &str) -> Entry {
    let mut data: Vec<u8> = s.bytes().filter(|b| b.is_ascii() && *b != 0).collect();
    data.push(0);
    Entry {
        tag,
        typ: ASCII,
        count: data.len() as u32,
        data,
    }
}

fn rational(tag: u16, (n, d): (u32, u32)) -> Entry {
    let mut data = n.to_le_bytes().to_vec();
    data.extend_from_slice(&d.to_le_bytes());
    Entry {
        tag,
        typ: RATIONAL,
        count: 1,
        data,
    }
}

/// Lays out one IFD (entries sorted by tag) and its value area at `base`.
fn ifd(mut entries: Vec<Entry>, base: usize) -> Vec<u8> {
    entries.sort_by_key(|e| e.tag);
    let mut data_off = base + 2 + 12 * entries.len() + 4;
    let (mut dir, mut area) = (Vec::new(), Vec::new());
    dir.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    for e in &entries {
        dir.extend_from_slice(&e.tag.to_le_bytes());
        dir.extend_from_slice(&e.typ.to_le_bytes());
        dir.extend_from_slice(&e.count.to_le_bytes());
        if e.data.len() <= 4 {
            let mut v = e.data.clone();
            v.resize(4, 0);
            dir.extend_from_slice(&v);
        } else {
            dir.extend_from_slice(&(data_off as u32).to_le_bytes());
            area.extend_from_slice(&e.data);
            if area.len() % 2 == 1 {
                area.push(0); // word alignment
            }
            data_off = base + 2 + 12 * entries.len() + 4 + area.len();
        }
    }
    dir.extend_from_slice(&0u32.to_le_bytes()); // no next IFD
    dir.extend_from_slice(&area);
    dir
}

/// Builds the TIFF-structured EXIF blob (without the JPEG `Exif\0\0` prefix).
pub fn build_exif(rec: &ExifRecord) -> Vec<u8> {
    let mut exif = vec![rational(0x829A, exposure_rational(rec.exposure))];
    if let Some(f) = rec.f_number {
        let hundredths = (f.max(0.0) * 100.0).round().min(u32::MAX as f64) as u128;
        let g = gcd(hundredths, 100).max(1);
        exif.push(rational(0x829D, ((hundredths / g) as u32, (100 / g) as u32)));
    }
    if let Some(iso) = rec.iso {
        let v = iso.min(u16::MAX as u32) as u16;
        exif.push(Entry {
            tag: 0x8827,
            typ: SHORT,
            count: 1,
            data: v.to_le_bytes().to_vec(),
        });
    }
    exif.push(Entry {
        tag: 0x9000,
        typ: UNDEFINED,
        count: 4,
        data: b"0232".to_vec(),
    });
    if let Some(dt) = &rec.date_time_original {
        exif.push(ascii(0x9003, dt));
    }
    if let Some(ss) = &rec.sub_sec {
        exif.push(ascii(0x9291, ss));
    }
    let ifd0 = |exif_at: u32| {
        let pointer = Entry {
            tag: 0x8769,
            typ: LONG,
            count: 1,
            data: exif_at.to_le_bytes().to_vec(),
        };
        ifd(vec![ascii(0x010F, &rec.make), ascii(0x0110, &rec.model), pointer], 8)
    };
    let exif_at = 8 + ifd0(0).len();
    let mut out = b"II\x2a\x00\x08\x00\x00\x00".to_vec();
    out.extend_from_slice(&ifd0(exif_at as u32));
    out.extend_from_slice(&ifd(exif, exif_at));
    out
}

/// Inserts `tiff` as an APP1 `Exif\0\0` segment right after the JPEG's SOI,
/// dropping any Exif APP1 the JPEG already had.
pub fn embed_in_jpeg(jpeg: &[u8], tiff: &[u8]) -> Result<Vec<u8>, Error> {
    if jpeg.len() < 4 || jpeg[..2] != [0xFF, 0xD8] {
        return Err(Error::encode("JPEG", "the image to tag is not a JPEG (no SOI marker)"));
    }
    let len = 2 + 6 + tiff.len();
    let seg_len = u16::try_from(len)
        .map_err(|_| Error::encode("JPEG", format!("EXIF blob of {len} bytes exceeds one APP1 segment")))?;
    let mut out = Vec::with_capacity(jpeg.len() + len + 2);
    out.extend_from_slice(&[0xFF, 0xD8, 0xFF, 0xE1]);
    out.extend_from_slice(&seg_len.to_be_bytes());
    out.extend_from_slice(b"Exif\0\0");
    out.extend_from_slice(tiff);
    // Copy the header segments, skipping old Exif APP1s, then the rest verbatim.
    let mut i = 2;
    while i + 4 <= jpeg.len() && jpeg[i] == 0xFF && (0xE0..=0xEF).contains(&jpeg[i + 1]) {
        let n = u16::from_be_bytes([jpeg[i + 2], jpeg[i + 3]]) as usize;
        if n < 2 {
            break; // corrupt length: copy the rest verbatim
        }
        let end = (i + 2 + n).min(jpeg.len());
        let is_exif = jpeg[i + 1] == 0xE1 && jpeg[i + 4..end].starts_with(b"Exif\0\0");
        if !is_exif {
            out.extend_from_slice(&jpeg[i..end]);
        }
        i = end;
    }
    out.extend_from_slice(&jpeg[i..]);
    Ok(out)
}

/// Encodes RGB samples (`3 * width * height`, 8 or 16 significant bits) as a
/// PNG with `tiff` in an `eXIf` chunk before the image data.
pub fn encode_png_with_exif(
    width: u32,
    height: u32,
    bit_depth: u8,
    rgb: &[u16],
    tiff: &[u8],
) -> Result<Vec<u8>, Error> {
    let bad = |d: String| Error::encode("PNG", d);
    if rgb.len() != 3 * width as usize * height as usize {
        return Err(bad(format!("{} samples for a {width}×{height} RGB image", rgb.len())));
    }
    let data: Vec<u8> = match bit_depth {
        8 => rgb.iter().map(|&v| v.min(255) as u8).collect(),
        16 => rgb.iter().flat_map(|v| v.to_be_bytes()).collect(),
        b => return Err(bad(format!("PNG frames are 8 or 16 bits, not {b}"))),
    };
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(if bit_depth == 8 {
        png::BitDepth::Eight
    } else {
        png::BitDepth::Sixteen
    });
    let mut w = enc.write_header().map_err(|e| bad(format!("PNG encoder: {e}")))?;
    w.write_chunk(png::chunk::eXIf, tiff)
        .map_err(|e| bad(format!("PNG encoder: {e}")))?;
    w.write_image_data(&data)
        .map_err(|e| bad(format!("PNG encoder: {e}")))?;
    w.finish().map_err(|e| bad(format!("PNG encoder: {e}")))?;
    Ok(out)
}

/// Reads the recorded exposure from a JPEG or PNG file.
pub fn read_exposure(path: &Path) -> Result<ReportedExposure, Error> {
    let bytes = std::fs::read(path).map_err(|e| Error::io("cannot read", path, e))?;
    read_exposure_from_bytes(&bytes, path)
}

/// Reads the recorded exposure from a JPEG's or PNG's bytes; `path` names
/// the file in errors.
pub fn read_exposure_from_bytes(bytes: &[u8], path: &Path) -> Result<ReportedExposure, Error> {
    use exif::{In, Tag, Value};
    let parsed = exif::Reader::new()
        .read_from_container(&mut std::io::Cursor::new(bytes))
        .map_err(|e| {
            let detail = match e {
                exif::Error::NotFound(_) => "has no EXIF metadata, so its exposure is unknown; make the tether/upload \
                     software keep metadata"
                    .to_string(),
                exif::Error::Io(e) => format!("truncated or unreadable EXIF ({e})"),
                e => format!("corrupt EXIF ({e})"),
            };
            Error::bad_input(path, detail)
        })?;
    let rational = |tag: Tag| match parsed.get_field(tag, In::PRIMARY).map(|f| &f.value) {
        Some(Value::Rational(v)) => v.first().copied(),
        _ => None,
    };
    let t = rational(Tag::ExposureTime)
        .ok_or_else(|| Error::bad_input(path, "EXIF has no ExposureTime (RATIONAL); cannot tell the exposure"))?;
    let exposure = rational_duration(t.num, t.denom)
        .ok_or_else(|| Error::bad_input(path, format!("EXIF ExposureTime {}/0 is invalid", t.num)))?;
    let f_number = rational(Tag::FNumber).filter(|r| r.denom != 0).map(|r| r.to_f64());
    let iso = parsed
        .get_field(Tag::PhotographicSensitivity, In::PRIMARY)
        .and_then(|f| f.value.get_uint(0));
    Ok(ReportedExposure {
        exposure,
        f_number,
        iso,
    })
}

#[cfg(test)]
mod tests;
