//! Pure pixel conversions from V4L2 capture formats to [`Frame::pixels`].
//!
//! In: one driver buffer (the `bytesused` part of it) and the negotiated
//! format. Out: RGB interleaved, row-major, `Vec<u16>` with 8 significant bits
//! per sample (`bit_depth = 8`), `3 * width * height` samples.
//!
//! - **YUYV** (`V4L2_PIX_FMT_YUYV`, YUV 4:2:2 packed `Y0 U Y1 V`): BT.601,
//!   limited ("studio") range, Y ∈ 16..=235 and Cb, Cr ∈ 16..=240, the V4L2
//!   default quantisation for YUV formats (V4L2 spec, "Colorspaces",
//!   `V4L2_QUANTIZATION_DEFAULT`). Coefficients from ITU-R BT.601-7:
//!   Kr = 0.299, Kb = 0.114, scaled by 255/219 (luma) and 255/224 (chroma).
//! - **MJPEG** (`V4L2_PIX_FMT_MJPEG`): one baseline JPEG per buffer, decoded
//!   by the `image` crate. Many UVC webcams omit the Huffman tables (the
//!   "AVI1" MJPEG convention: the tables are fixed, JPEG Annex K.3, and left
//!   out); [`with_default_huffman_tables`] inserts them when absent.
//!
//! Nothing here panics on device data: odd widths, short buffers and corrupt
//! JPEGs are [`CameraError::BadData`].
//!
//! [`Frame::pixels`]: crate::image::Frame::pixels

use std::borrow::Cow;

use crate::error::CameraError;

/// Fixed-point scale of the YUV → RGB coefficients (16 fractional bits).
const FIX: f64 = 65536.0;
/// Luma scale 255/219.
const C_Y: i32 = (255.0 / 219.0 * FIX + 0.5) as i32;
/// Cr → R: 2(1 − Kr) · 255/224.
const C_RV: i32 = (2.0 * (1.0 - 0.299) * 255.0 / 224.0 * FIX + 0.5) as i32;
/// Cb → G: 2(1 − Kb)·Kb/Kg · 255/224.
const C_GU: i32 = (2.0 * (1.0 - 0.114) * 0.114 / 0.587 * 255.0 / 224.0 * FIX + 0.5) as i32;
/// Cr → G: 2(1 − Kr)·Kr/Kg · 255/224.
const C_GV: i32 = (2.0 * (1.0 - 0.299) * 0.299 / 0.587 * 255.0 / 224.0 * FIX + 0.5) as i32;
/// Cb → B: 2(1 − Kb) · 255/224.
const C_BU: i32 = (2.0 * (1.0 - 0.114) * 255.0 / 224.0 * FIX + 0.5) as i32;

/// Converts one BT.601 limited-range YCbCr sample to 8-bit RGB (rounded to
/// nearest, clamped to 0..=255).
pub fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let y = (i32::from(y) - 16) * C_Y;
    let u = i32::from(u) - 128;
    let v = i32::from(v) - 128;
    let fin = |x: i32| ((x + (1 << 15)) >> 16).clamp(0, 255) as u8;
    [fin(y + C_RV * v), fin(y - C_GU * u - C_GV * v), fin(y + C_BU * u)]
}

/// Encodes 8-bit RGB samples (`3 × width × height`, row-major, `width`
/// even) as YUYV: the inverse of [`yuyv_to_rgb`], BT.601 limited range,
/// Y′ = Kr R + (1 − Kr − Kb) G + Kb B, Y = 16 + 219/255 Y′,
/// Cb = 128 + 224/255 (B − Y′)/(2 − 2Kb), Cr = 128 + 224/255 (R − Y′)/(2 − 2Kr);
/// each pair of pixels shares the chroma of their mean. `luma_offset` is
/// added to Y (a camera's brightness control). Fixed point (16 fraction
/// bits, rounded): integer arithmetic, cheap even under CPU emulation. Used
/// by the simulated UVC camera ([`super::sim::uvc`]).
pub fn rgb_to_yuyv(rgb: &[u16], luma_offset: i32) -> Vec<u8> {
    const KR: f64 = 0.299;
    const KB: f64 = 0.114;
    const KG: f64 = 1.0 - KR - KB;
    const ONE: f64 = 65536.0;
    let fix = |x: f64| (x * ONE).round() as i64;
    let (ys, cs) = (219.0 / 255.0, 224.0 / 255.0);
    let y_k = [fix(KR * ys), fix(KG * ys), fix(KB * ys)];
    // Cb and Cr of the R, G, B sums of a pair (hence the extra halving).
    let cb_k = [-KR, -KG, 1.0 - KB].map(|k| fix(k * cs / (2.0 - 2.0 * KB) / 2.0));
    let cr_k = [1.0 - KR, -KG, -KB].map(|k| fix(k * cs / (2.0 - 2.0 * KR) / 2.0));
    let half = 1i64 << 15;
    let y_base = (16 + i64::from(luma_offset)) << 16;
    let dot = |k: &[i64; 3], p: [i64; 3]| k[0] * p[0] + k[1] * p[1] + k[2] * p[2];
    let code = |x: i64| (x >> 16).clamp(0, 255) as u8;
    let mut out = Vec::with_capacity(rgb.len() / 3 * 2);
    for pair in rgb.chunks_exact(6) {
        let a = [pair[0], pair[1], pair[2]].map(i64::from);
        let b = [pair[3], pair[4], pair[5]].map(i64::from);
        let sum = [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
        let c = (128 << 16) + half;
        out.extend([
            code(y_base + half + dot(&y_k, a)),
            code(c + dot(&cb_k, sum)),
            code(y_base + half + dot(&y_k, b)),
            code(c + dot(&cr_k, sum)),
        ]);
    }
    out
}

/// Number of RGB samples for a `width × height` frame, or `BadData`.
fn sample_count(camera: &str, width: u32, height: u32) -> Result<usize, CameraError> {
    if width == 0 || height == 0 {
        return Err(bad(camera, format!("frame size {width}x{height} is empty")));
    }
    (width as usize)
        .checked_mul(height as usize)
        .and_then(|n| n.checked_mul(3))
        .ok_or_else(|| bad(camera, format!("frame size {width}x{height} is too large")))
}

fn bad(camera: &str, detail: String) -> CameraError {
    CameraError::BadData {
        camera: camera.to_string(),
        detail,
    }
}

/// Converts a packed YUYV (`Y0 U Y1 V`) buffer to RGB.
///
/// `stride` is the driver's `bytesperline`; 0 means tightly packed
/// (`2 * width`). Errors: odd or zero width, a stride shorter than a row, or a
/// buffer shorter than `stride * (height − 1) + 2 * width` (a truncated frame,
/// typically USB bandwidth trouble).
pub fn yuyv_to_rgb(camera: &str, data: &[u8], width: u32, height: u32, stride: usize) -> Result<Vec<u16>, CameraError> {
    let n = sample_count(camera, width, height)?;
    if !width.is_multiple_of(2) {
        return Err(bad(
            camera,
            format!("YUYV width {width} is odd; YUYV packs pixels in pairs"),
        ));
    }
    let row = width as usize * 2;
    let stride = if stride == 0 { row } else { stride };
    if stride < row {
        return Err(bad(
            camera,
            format!("YUYV stride {stride} B is shorter than a {width}-pixel row ({row} B)"),
        ));
    }
    let need = stride
        .checked_mul(height as usize - 1)
        .and_then(|s| s.checked_add(row))
        .ok_or_else(|| bad(camera, format!("YUYV frame {width}x{height} is too large")))?;
    if data.len() < need {
        return Err(bad(
            camera,
            format!(
                "YUYV frame has {} bytes, {width}x{height} needs {need} (truncated frame?)",
                data.len()
            ),
        ));
    }
    let mut out = Vec::with_capacity(n);
    for r in 0..height as usize {
        let line = &data[r * stride..r * stride + row];
        for q in line.chunks_exact(4) {
            for y in [q[0], q[2]] {
                out.extend(yuv_to_rgb(y, q[1], q[3]).map(u16::from));
            }
        }
    }
    Ok(out)
}

/// Decodes one MJPEG buffer to RGB, checking that it is `width × height`.
///
/// Inserts the standard Huffman tables when the frame has none (see the
/// module docs). A buffer that is not a JPEG, a corrupt one, or one of the
/// wrong size is `BadData`.
pub fn mjpeg_to_rgb(camera: &str, data: &[u8], width: u32, height: u32) -> Result<Vec<u16>, CameraError> {
    let n = sample_count(camera, width, height)?;
    if data.len() < 4 || data[0] != 0xFF || data[1] != 0xD8 {
        return Err(bad(
            camera,
            format!(
                "MJPEG frame of {} bytes does not start with a JPEG SOI marker (FF D8)",
                data.len()
            ),
        ));
    }
    let jpeg = with_default_huffman_tables(data);
    // A decoder bug must not take the capture thread down: treat a panic in
    // the decoder as a corrupt frame.
    let decoded = std::panic::catch_unwind(|| image::load_from_memory_with_format(&jpeg, image::ImageFormat::Jpeg))
        .map_err(|_| bad(camera, "corrupt MJPEG frame: the JPEG decoder panicked".into()))?
        .map_err(|e| bad(camera, format!("corrupt MJPEG frame ({} bytes): {e}", data.len())))?;
    let rgb = decoded.to_rgb8();
    if rgb.width() != width || rgb.height() != height {
        return Err(bad(
            camera,
            format!(
                "MJPEG frame is {}x{}, the negotiated format is {width}x{height}",
                rgb.width(),
                rgb.height()
            ),
        ));
    }
    let out: Vec<u16> = rgb.as_raw().iter().map(|&b| u16::from(b)).collect();
    debug_assert_eq!(out.len(), n);
    Ok(out)
}

/// Returns the JPEG with the standard Huffman tables (JPEG Annex K.3, the
/// OpenDML MJPEG tables) inserted after SOI if it has no DHT segment before
/// its first SOS; otherwise (or if the markers cannot be parsed, which the
/// decoder then reports) returns it unchanged.
pub fn with_default_huffman_tables(jpeg: &[u8]) -> Cow<'_, [u8]> {
    let mut i = 2;
    loop {
        // Skip fill bytes: a marker is one or more 0xFF then the code.
        while jpeg.get(i) == Some(&0xFF) && jpeg.get(i + 1) == Some(&0xFF) {
            i += 1;
        }
        let (Some(&0xFF), Some(&code)) = (jpeg.get(i), jpeg.get(i + 1)) else {
            return Cow::Borrowed(jpeg);
        };
        match code {
            0xC4 => return Cow::Borrowed(jpeg),
            0xDA => break,
            0x01 | 0xD0..=0xD7 => i += 2,
            _ => {
                let (Some(&hi), Some(&lo)) = (jpeg.get(i + 2), jpeg.get(i + 3)) else {
                    return Cow::Borrowed(jpeg);
                };
                i += 2 + usize::from(u16::from_be_bytes([hi, lo]));
            }
        }
    }
    let mut out = Vec::with_capacity(jpeg.len() + 420);
    out.extend_from_slice(&jpeg[..2]);
    let tables: [(u8, &[u8; 16], &[u8]); 4] = [
        (0x00, &DC_LUMA_BITS, &DC_VALUES),
        (0x10, &AC_LUMA_BITS, &AC_LUMA_VALUES),
        (0x01, &DC_CHROMA_BITS, &DC_VALUES),
        (0x11, &AC_CHROMA_BITS, &AC_CHROMA_VALUES),
    ];
    let len: usize = 2 + tables.iter().map(|t| 17 + t.2.len()).sum::<usize>();
    out.extend_from_slice(&[0xFF, 0xC4]);
    out.extend_from_slice(&(len as u16).to_be_bytes());
    for (class_id, bits, values) in tables {
        out.push(class_id);
        out.extend_from_slice(bits);
        out.extend_from_slice(values);
    }
    out.extend_from_slice(&jpeg[2..]);
    Cow::Owned(out)
}

// JPEG Annex K.3, Tables K.3–K.6: code counts per length, then the values.
const DC_LUMA_BITS: [u8; 16] = [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0];
const DC_CHROMA_BITS: [u8; 16] = [0, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0];
const DC_VALUES: [u8; 12] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11];
const AC_LUMA_BITS: [u8; 16] = [0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7D];
const AC_CHROMA_BITS: [u8; 16] = [0, 2, 1, 2, 4, 4, 3, 4, 7, 5, 4, 4, 0, 1, 2, 0x77];
#[rustfmt::skip]
const AC_LUMA_VALUES: [u8; 162] = [
    0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51, 0x61, 0x07,
    0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xA1, 0x08, 0x23, 0x42, 0xB1, 0xC1, 0x15, 0x52, 0xD1, 0xF0,
    0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0A, 0x16, 0x17, 0x18, 0x19, 0x1A, 0x25, 0x26, 0x27, 0x28,
    0x29, 0x2A, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48, 0x49,
    0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68, 0x69,
    0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89,
    0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4, 0xA5, 0xA6, 0xA7,
    0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3, 0xC4, 0xC5,
    0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9, 0xDA, 0xE1, 0xE2,
    0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8, 0xE9, 0xEA, 0xF1, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8,
    0xF9, 0xFA,
];
#[rustfmt::skip]
const AC_CHROMA_VALUES: [u8; 162] = [
    0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07, 0x61, 0x71,
    0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xA1, 0xB1, 0xC1, 0x09, 0x23, 0x33, 0x52, 0xF0,
    0x15, 0x62, 0x72, 0xD1, 0x0A, 0x16, 0x24, 0x34, 0xE1, 0x25, 0xF1, 0x17, 0x18, 0x19, 0x1A, 0x26,
    0x27, 0x28, 0x29, 0x2A, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48,
    0x49, 0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68,
    0x69, 0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A, 0x82, 0x83, 0x84, 0x85, 0x86, 0x87,
    0x88, 0x89, 0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4, 0xA5,
    0xA6, 0xA7, 0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3,
    0xC4, 0xC5, 0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9, 0xDA,
    0xE2, 0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8, 0xE9, 0xEA, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8,
    0xF9, 0xFA,
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuv_reference_values() {
        // Hand-computed with R = 1.164383(Y−16) + 1.596027(V−128),
        // G = 1.164383(Y−16) − 0.391762(U−128) − 0.812968(V−128),
        // B = 1.164383(Y−16) + 2.017232(U−128).
        assert_eq!(yuv_to_rgb(235, 128, 128), [255, 255, 255]);
        assert_eq!(yuv_to_rgb(16, 128, 128), [0, 0, 0]);
        assert_eq!(yuv_to_rgb(126, 128, 128), [128, 128, 128]); // 128.08
        assert_eq!(yuv_to_rgb(100, 150, 80), [21, 128, 142]); // 21.20, 128.21, 142.19
        assert_eq!(yuv_to_rgb(81, 90, 240), [254, 0, 0]); // BT.601 red: 254.44, −0.48, −0.97
        assert_eq!(yuv_to_rgb(41, 240, 110), [0, 0, 255]); // blue: 0.38, −0.13, 255.04
                                                           // Out of the studio range: clamped, never wrapped.
        assert_eq!(yuv_to_rgb(255, 128, 128), [255, 255, 255]);
        assert_eq!(yuv_to_rgb(0, 128, 128), [0, 0, 0]);
        assert_eq!(yuv_to_rgb(255, 255, 255), [255, 125, 255]); // 480.98, 125.29, 534.48
    }

    #[test]
    fn rgb_to_yuyv_inverts_the_decoder() {
        // Flat colours survive the round trip within one code (8-bit
        // limited range has 219 luma levels for 256 RGB codes).
        for rgb in [
            [0u16, 0, 0],
            [255, 255, 255],
            [128, 128, 128],
            [200, 40, 90],
            [10, 220, 30],
        ] {
            let pixels: Vec<u16> = rgb.iter().chain(&rgb).copied().collect();
            let yuyv = rgb_to_yuyv(&pixels, 0);
            let back = yuyv_to_rgb("t", &yuyv, 2, 1, 4).unwrap();
            for (c, (&got, &want)) in back.iter().zip(pixels.iter()).enumerate() {
                assert!(
                    got.abs_diff(want) <= 1,
                    "{rgb:?} channel {c}: {got} after the round trip"
                );
            }
        }
        assert_eq!(
            rgb_to_yuyv(&[0; 6], 0),
            vec![16, 128, 16, 128],
            "black is Y 16, neutral chroma"
        );
        assert_eq!(rgb_to_yuyv(&[0; 6], 10)[0], 26, "the luma offset");
    }

    #[test]
    fn yuyv_layout_and_stride() {
        // 2x2: row 0 = white pair, row 1 = black + grey (chroma shared per pair,
        // so both pixels of the pair are neutral). Stride 6 = 4 + 2 padding bytes.
        let data = [235, 128, 235, 128, 9, 9, 16, 128, 126, 128];
        let rgb = yuyv_to_rgb("t", &data, 2, 2, 6).unwrap();
        assert_eq!(rgb, vec![255, 255, 255, 255, 255, 255, 0, 0, 0, 128, 128, 128]);
        // Chroma order: Y0 U Y1 V; U = 150, V = 80 → the colour above.
        let rgb = yuyv_to_rgb("t", &[100, 150, 100, 80], 2, 1, 0).unwrap();
        assert_eq!(rgb, vec![21, 128, 142, 21, 128, 142]);
    }

    #[test]
    fn yuyv_bad_geometry_is_an_error() {
        let data = vec![128u8; 64];
        let e = yuyv_to_rgb("cam0", &data, 3, 2, 0).unwrap_err();
        assert!(
            matches!(&e, CameraError::BadData { camera, detail }
            if camera == "cam0" && detail.contains("odd")),
            "{e}"
        );
        let e = yuyv_to_rgb("cam0", &data, 8, 8, 0).unwrap_err(); // needs 128 B
        assert!(e.to_string().contains("needs 128"), "{e}");
        assert!(yuyv_to_rgb("cam0", &data, 4, 2, 4).is_err()); // stride < 8
        assert!(yuyv_to_rgb("cam0", &data, 0, 2, 0).is_err());
        assert!(yuyv_to_rgb("cam0", &[], 2, 1, 0).is_err());
        assert!(yuyv_to_rgb("cam0", &data, u32::MAX - 1, u32::MAX, 0).is_err());
    }

    fn encode_jpeg(w: u32, h: u32) -> (Vec<u8>, image::RgbImage) {
        let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 255 / w) as u8, (y * 255 / h) as u8, 90]));
        let mut buf = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, 95)
            .encode_image(&img)
            .unwrap();
        (buf, img)
    }

    /// Removes every DHT segment before SOS, as AVI1-style webcams send it.
    fn strip_dht(jpeg: &[u8]) -> Vec<u8> {
        let mut out = jpeg[..2].to_vec();
        let mut i = 2;
        while jpeg[i + 1] != 0xDA {
            let len = usize::from(u16::from_be_bytes([jpeg[i + 2], jpeg[i + 3]]));
            if jpeg[i + 1] != 0xC4 {
                out.extend_from_slice(&jpeg[i..i + 2 + len]);
            }
            i += 2 + len;
        }
        out.extend_from_slice(&jpeg[i..]);
        out
    }

    #[test]
    fn mjpeg_decodes_close_to_source() {
        let (jpeg, img) = encode_jpeg(32, 16);
        let rgb = mjpeg_to_rgb("t", &jpeg, 32, 16).unwrap();
        assert_eq!(rgb.len(), 32 * 16 * 3);
        let max_err = rgb
            .iter()
            .zip(img.as_raw())
            .map(|(&a, &b)| (i32::from(a) - i32::from(b)).abs())
            .max()
            .unwrap();
        assert!(max_err <= 12, "JPEG q95 error {max_err}");
        assert!(mjpeg_to_rgb("t", &jpeg, 16, 16).is_err(), "size mismatch");
    }

    #[test]
    fn mjpeg_without_huffman_tables_gets_the_standard_ones() {
        let (jpeg, _) = encode_jpeg(16, 16);
        assert!(matches!(with_default_huffman_tables(&jpeg), Cow::Borrowed(_)));
        let stripped = strip_dht(&jpeg);
        assert!(stripped.len() < jpeg.len() - 400);
        // Without the fix-up the decoder cannot read it ...
        assert!(image::load_from_memory_with_format(&stripped, image::ImageFormat::Jpeg).is_err());
        // ... with it, it decodes to exactly the same pixels (the encoder used
        // the Annex K tables too).
        let a = mjpeg_to_rgb("t", &jpeg, 16, 16).unwrap();
        let b = mjpeg_to_rgb("t", &stripped, 16, 16).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn corrupt_mjpeg_is_bad_data() {
        let e = mjpeg_to_rgb("cam1", b"not a jpeg at all", 4, 4).unwrap_err();
        assert!(matches!(&e, CameraError::BadData { detail, .. } if detail.contains("SOI")));
        let mut junk = vec![0xFF, 0xD8];
        junk.extend((0..500u32).map(|i| (i * 37 % 251) as u8));
        let e = mjpeg_to_rgb("cam1", &junk, 4, 4).unwrap_err();
        assert!(
            matches!(&e, CameraError::BadData { camera, detail }
            if camera == "cam1" && detail.contains("corrupt MJPEG")),
            "{e}"
        );
        // Truncated inside a marker segment: an error, not a panic.
        let (jpeg, _) = encode_jpeg(16, 16);
        assert!(mjpeg_to_rgb("cam1", &jpeg[..40], 16, 16).is_err());
        assert!(mjpeg_to_rgb("cam1", &[0xFF, 0xD8, 0xFF], 16, 16).is_err());
    }
}
