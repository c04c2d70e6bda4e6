//! Radiance `.hdr` files (RGBE): Greg Ward, "Real Pixels", *Graphics Gems II*
//! (1991), and the Radiance file-format notes (`color.c`, `header.c`).
//!
//! - [`write_rgbe`]: a [`RadianceMap`]'s `pixels` as `#?RADIANCE`,
//!   `FORMAT=32-bit_rle_rgbe`, resolution `-Y H +X W`, with new-style
//!   run-length-encoded scanlines (flat scanlines where the width is outside
//!   8..=32767, where RLE is undefined). Written atomically. Variance, valid
//!   counts and flags are not stored (RGBE has no room for them): use
//!   [`crate::io::exr`] to keep them. The map's metadata goes into header
//!   lines `LIGHTPROBE_UNITS=`, `LIGHTPROBE_CAMERA=` and
//!   `LIGHTPROBE_EXPOSURES=`.
//! - [`read_rgbe`]: new-style RLE, flat and old-style (`1,1,1,n`) run-length
//!   scanlines, orientations `±Y H ±X W`; header `EXPOSURE=` values are
//!   divided out, as Radiance does. Variance, valid and flags read as 0.
//!
//! **Precision.** RGBE shares one 8-bit exponent among three 8-bit mantissas:
//! the largest channel keeps ~0.4 % relative precision, smaller ones keep the
//! same absolute step. Encoding truncates (Ward); decoding adds half a step
//! (Radiance's `colr_color`), except that a zero mantissa decodes to 0.
//! The range is 2⁻¹²⁸..2¹²⁷ (~3e-39..1.7e38): smaller values become 0; larger,
//! negative, NaN or infinite values are refused with an error.

use std::path::Path;

use rayon::prelude::*;

use crate::error::Error;
use crate::image::{RadianceMap, RadianceMeta};

/// Largest width or height accepted on read (a guard against corrupt headers).
const MAX_DIM: usize = 1 << 17;

/// Writes `map.pixels` as a Radiance RGBE file (see the module docs).
pub fn write_rgbe(path: &Path, map: &RadianceMap) -> Result<(), Error> {
    let (w, h) = (map.width as usize, map.height as usize);
    if w == 0 || h == 0 || map.pixels.len() != w * h {
        return Err(Error::bad_input(
            path,
            format!("refusing to write a {w}×{h} map with {} rgb values", map.pixels.len()),
        ));
    }
    let mut out = Vec::with_capacity(w * h * 4 + 256);
    out.extend_from_slice(b"#?RADIANCE\nSOFTWARE=lightprobe\n");
    let clean = |s: &str| s.replace(['\n', '\r'], " ");
    out.extend_from_slice(format!("LIGHTPROBE_UNITS={}\n", clean(&map.meta.units)).as_bytes());
    out.extend_from_slice(format!("LIGHTPROBE_CAMERA={}\n", clean(&map.meta.camera_id)).as_bytes());
    let exposures: Vec<String> = map.meta.exposures_s.iter().map(|e| e.to_string()).collect();
    out.extend_from_slice(format!("LIGHTPROBE_EXPOSURES={}\n", exposures.join(",")).as_bytes());
    out.extend_from_slice(format!("FORMAT=32-bit_rle_rgbe\n\n-Y {h} +X {w}\n").as_bytes());

    // Scanlines are encoded in parallel, then joined in order (the first bad
    // pixel in raster order is the one reported).
    let lines: Vec<Result<Vec<u8>, Error>> = map
        .pixels
        .par_chunks(w)
        .enumerate()
        .map(|(y, row)| encode_scanline(path, y, row))
        .collect();
    for line in lines {
        out.extend_from_slice(&line?);
    }
    crate::io::atomic::write_atomic(path, &out)
}

/// Scanline `y` of the file: new-style RLE where the width allows, else flat.
fn encode_scanline(path: &Path, y: usize, row: &[[f32; 3]]) -> Result<Vec<u8>, Error> {
    let w = row.len();
    let mut line = vec![[0u8; 4]; w];
    for (x, (px, &rgb)) in line.iter_mut().zip(row).enumerate() {
        *px = to_rgbe(rgb).ok_or_else(|| {
            Error::bad_input(
                path,
                format!("refusing to write: pixel ({x}, {y}) is {rgb:?}; RGBE holds finite values in 0..1.7e38 only"),
            )
        })?;
    }
    let mut out = Vec::with_capacity(w * 4 + 4);
    if (8..=0x7fff).contains(&w) {
        out.extend_from_slice(&[2, 2, (w >> 8) as u8, (w & 0xff) as u8]);
        let mut bytes = vec![0u8; w];
        for c in 0..4 {
            for (b, p) in bytes.iter_mut().zip(&line) {
                *b = p[c];
            }
            rle_encode(&bytes, &mut out);
        }
    } else {
        out.extend(line.iter().flatten());
    }
    Ok(out)
}

/// Reads a Radiance RGBE file into a [`RadianceMap`] (see the module docs).
pub fn read_rgbe(path: &Path) -> Result<RadianceMap, Error> {
    let bytes = std::fs::read(path).map_err(|e| Error::io("cannot read", path, e))?;
    let bad = |detail: String| Error::bad_input(path, detail);
    let mut r = Reader { bytes: &bytes, pos: 0 };

    let magic = r.line().ok_or_else(|| bad("empty file: not a Radiance .hdr".into()))?;
    if !magic.starts_with(b"#?") {
        return Err(bad(
            "not a Radiance .hdr file (it does not start with #?RADIANCE)".into()
        ));
    }
    let mut meta = RadianceMeta::default();
    let mut exposure = 1f64;
    loop {
        let line = r
            .line()
            .ok_or_else(|| bad("truncated header: no blank line before the resolution".into()))?;
        if line.is_empty() {
            break;
        }
        let text = String::from_utf8_lossy(line);
        let (key, value) = text.split_once('=').unwrap_or((&text, ""));
        match key.trim() {
            "FORMAT" if value.trim() != "32-bit_rle_rgbe" => {
                return Err(bad(format!(
                    "FORMAT={value} is not supported (only 32-bit_rle_rgbe); convert it to RGB first"
                )));
            }
            "EXPOSURE" => match value.trim().parse::<f64>() {
                Ok(e) if e.is_finite() && e > 0.0 => exposure *= e,
                _ => return Err(bad(format!("bad header line EXPOSURE={value}"))),
            },
            "LIGHTPROBE_UNITS" => meta.units = value.to_string(),
            "LIGHTPROBE_CAMERA" => meta.camera_id = value.to_string(),
            "LIGHTPROBE_EXPOSURES" => {
                meta.exposures_s = value
                    .split(',')
                    .filter(|s| !s.trim().is_empty())
                    .map(|s| s.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| bad(format!("bad header line LIGHTPROBE_EXPOSURES={value}")))?;
            }
            _ => {}
        }
    }
    let res = r.line().ok_or_else(|| bad("truncated: no resolution line".into()))?;
    let res = String::from_utf8_lossy(res).into_owned();
    let (flip_y, h, flip_x, w) = parse_resolution(&res).ok_or_else(|| {
        bad(format!(
            "resolution line {res:?} is not `±Y H ±X W` (transposed images are not supported)"
        ))
    })?;

    let n = w * h;
    let mut rgb = Vec::with_capacity(n.min(1 << 22));
    let mut line = vec![[0u8; 4]; w];
    for y in 0..h {
        read_scanline(&mut r, &mut line)
            .map_err(|why| bad(format!("scanline {y} of {h} (width {w}): {why} at byte {}", r.pos)))?;
        rgb.extend(line.iter().map(|p| from_rgbe(*p, exposure)));
    }
    let mut map = RadianceMap::zeros(w as u32, h as u32);
    map.pixels = if flip_x || flip_y {
        let src = |i: usize| {
            let (x, y) = (i % w, i / w);
            (if flip_y { h - 1 - y } else { y }) * w + if flip_x { w - 1 - x } else { x }
        };
        (0..n).map(|i| rgb[src(i)]).collect()
    } else {
        rgb
    };
    map.meta = meta;
    Ok(map)
}

/// `-Y H +X W` and its ±Y/±X variants → (bottom-up, H, right-to-left, W).
fn parse_resolution(line: &str) -> Option<(bool, usize, bool, usize)> {
    let parts: Vec<&str> = line.split_whitespace().collect();
    let [ys, hs, xs, ws] = parts.as_slice() else {
        return None;
    };
    let flip_y = match *ys {
        "-Y" => false,
        "+Y" => true,
        _ => return None,
    };
    let flip_x = match *xs {
        "+X" => false,
        "-X" => true,
        _ => return None,
    };
    let (h, w) = (hs.parse::<usize>().ok()?, ws.parse::<usize>().ok()?);
    let ok = |d: usize| (1..=MAX_DIM).contains(&d);
    (ok(h) && ok(w) && w * h <= u32::MAX as usize).then_some((flip_y, h, flip_x, w))
}

/// A cursor over the file's bytes; every read is bounds-checked.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// The next line without its `\n`, or `None` at the end.
    fn line(&mut self) -> Option<&'a [u8]> {
        let rest = self.bytes.get(self.pos..)?;
        let end = rest.iter().position(|&b| b == b'\n')?;
        self.pos += end + 1;
        Some(&rest[..end])
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], &'static str> {
        let out = self.bytes.get(self.pos..self.pos + n).ok_or("file is truncated")?;
        self.pos += n;
        Ok(out)
    }
}

/// One scanline: new-style RLE if it starts with `2 2 W/256 W%256`,
/// otherwise flat pixels with old-style `1 1 1 n` runs.
fn read_scanline(r: &mut Reader, line: &mut [[u8; 4]]) -> Result<(), &'static str> {
    let w = line.len();
    let first = r.take(4)?;
    if (8..=0x7fff).contains(&w) && first[0] == 2 && first[1] == 2 && first[2] & 0x80 == 0 {
        if ((first[2] as usize) << 8 | first[3] as usize) != w {
            return Err("RLE scanline length does not match the image width");
        }
        for c in 0..4 {
            let mut x = 0;
            while x < w {
                let count = r.take(1)?[0] as usize;
                if count > 128 {
                    let run = count - 128;
                    let value = r.take(1)?[0];
                    let dst = line.get_mut(x..x + run).ok_or("RLE run overruns the scanline")?;
                    dst.iter_mut().for_each(|p| p[c] = value);
                    x += run;
                } else {
                    if count == 0 {
                        return Err("zero-length RLE literal");
                    }
                    let src = r.take(count)?;
                    let dst = line.get_mut(x..x + count).ok_or("RLE literal overruns the scanline")?;
                    dst.iter_mut().zip(src).for_each(|(p, &v)| p[c] = v);
                    x += count;
                }
            }
        }
        return Ok(());
    }
    let mut pixel: [u8; 4] = [first[0], first[1], first[2], first[3]];
    let (mut x, mut shift) = (0usize, 0u32);
    loop {
        if pixel[..3] == [1, 1, 1] && x > 0 {
            // Old-style run: repeat the previous pixel; consecutive runs scale up.
            let run = (pixel[3] as usize).checked_shl(shift).ok_or("bad old-style run")?;
            let prev = line[x - 1];
            let dst = line.get_mut(x..x + run).ok_or("old-style run overruns the scanline")?;
            dst.fill(prev);
            x += run;
            shift += 8;
        } else {
            line[x] = pixel;
            x += 1;
            shift = 0;
        }
        if x >= w {
            return Ok(());
        }
        let p = r.take(4)?;
        pixel = [p[0], p[1], p[2], p[3]];
    }
}

/// Ward's `float2rgbe`, or `None` for values RGBE cannot hold.
fn to_rgbe(rgb: [f32; 3]) -> Option<[u8; 4]> {
    if rgb.iter().any(|v| !v.is_finite() || *v < 0.0) {
        return None;
    }
    let v = rgb[0].max(rgb[1]).max(rgb[2]) as f64;
    if v <= 0.0 {
        return Some([0; 4]);
    }
    // frexp: v = m·2^e with m in [0.5, 1), read from the exponent field of
    // v as an f64 (exact, and normal even for f32 subnormals): e = field − 1022.
    let e = ((v.to_bits() >> 52) & 0x7ff) as i32 - 1022;
    if e > 127 {
        return None;
    }
    if e < -127 {
        return Some([0; 4]);
    }
    // Mantissa scale 256·m/v = 2^(8−e), exactly (a normal f64 for e in −127..=127).
    let k = f64::from_bits(((1023 + 8 - e) as u64) << 52);
    let q = |c: f32| ((c as f64 * k) as u32).min(255) as u8;
    Some([q(rgb[0]), q(rgb[1]), q(rgb[2]), (e + 128) as u8])
}

/// Radiance's `colr_color` (mantissa + ½ step; 0 stays 0), divided by the
/// header's cumulative `EXPOSURE`.
fn from_rgbe(p: [u8; 4], exposure: f64) -> [f32; 3] {
    if p[3] == 0 {
        return [0.0; 3];
    }
    let f = 2f64.powi(p[3] as i32 - (128 + 8)) / exposure;
    let d = |m: u8| if m == 0 { 0.0 } else { ((m as f64 + 0.5) * f) as f32 };
    [d(p[0]), d(p[1]), d(p[2])]
}

/// New-style RLE for one component of a scanline: runs of ≥ 4 equal bytes as
/// `128 + n, value` (n ≤ 127), everything else as `n, bytes…` (n ≤ 128).
fn rle_encode(data: &[u8], out: &mut Vec<u8>) {
    let run_at = |i: usize| data[i..].iter().take(127).take_while(|&&b| b == data[i]).count();
    let mut i = 0;
    while i < data.len() {
        let run = run_at(i);
        if run >= 4 {
            out.extend_from_slice(&[128 + run as u8, data[i]]);
            i += run;
            continue;
        }
        let start = i;
        while i < data.len() && i - start < 128 && run_at(i) < 4 {
            i += 1;
        }
        out.push((i - start) as u8);
        out.extend_from_slice(&data[start..i]);
    }
}

#[cfg(test)]
mod tests;
