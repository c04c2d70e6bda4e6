//! Frames as PNG: 8-bit for 8-bit sensors, 16-bit (left-aligned, so that a
//! 10- or 12-bit code v is stored as v·2^(16−bits)) otherwise. Written
//! atomically. Also reads them back, with clear errors for corrupt files.

use std::path::Path;

use crate::error::Error;
use crate::image::{Frame, Gray8, RgbImage};
use crate::io::atomic::write_atomic_with;

/// Encodes `frame` as PNG bytes.
pub fn encode_frame(frame: &Frame) -> Result<Vec<u8>, Error> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, frame.width, frame.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_compression(png::Compression::Fast);
        let data: Vec<u8> = if frame.bit_depth <= 8 {
            enc.set_depth(png::BitDepth::Eight);
            frame.pixels.iter().map(|&v| v.min(255) as u8).collect()
        } else {
            enc.set_depth(png::BitDepth::Sixteen);
            let shift = 16 - frame.bit_depth.min(16) as u32;
            frame.pixels.iter().flat_map(|&v| (v << shift).to_be_bytes()).collect()
        };
        let mut w = enc.write_header().map_err(|e| Error::encode("PNG", e))?;
        w.write_image_data(&data).map_err(|e| Error::encode("PNG", e))?;
    }
    Ok(out)
}

/// Encodes 8-bit samples (`channels` = 1 grey, 3 RGB, row-major) as PNG
/// bytes: the one encoder behind plots, calibration rasters and simulated
/// board views.
pub fn encode_8bit(width: u32, height: u32, channels: u8, data: &[u8]) -> Result<Vec<u8>, Error> {
    let color = match channels {
        1 => png::ColorType::Grayscale,
        3 => png::ColorType::Rgb,
        n => {
            return Err(Error::invalid(
                "the PNG image",
                format!("{n} channels: only 1 (grey) or 3 (RGB)"),
            ))
        }
    };
    let err = |e: png::EncodingError| Error::encode("PNG", e);
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width, height);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(err)?;
    w.write_image_data(data).map_err(err)?;
    w.finish().map_err(err)?;
    Ok(out)
}

impl Gray8 {
    /// Encodes as an 8-bit greyscale PNG.
    pub fn to_png(&self) -> Result<Vec<u8>, Error> {
        encode_8bit(self.width, self.height, 1, &self.pixels)
    }
}

/// Writes a frame as PNG, atomically.
pub fn write_frame_png(path: &Path, frame: &Frame) -> Result<(), Error> {
    let bytes = encode_frame(frame)?;
    write_atomic_with(path, |w| std::io::Write::write_all(w, &bytes))
}

/// A PNG's decoder after its header, set to expand to 8 or 16 bits.
fn open_png(path: &Path) -> Result<png::Reader<std::io::BufReader<std::fs::File>>, Error> {
    let file = std::fs::File::open(path).map_err(|e| Error::io("cannot open", path, e))?;
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND);
    dec.read_info().map_err(|e| corrupt_png(path, e))
}

fn corrupt_png(path: &Path, e: png::DecodingError) -> Error {
    Error::bad_input(
        path,
        format!("not a readable PNG ({e}); re-export or re-capture the frame"),
    )
}

/// The width, height and bit depth (8 or 16) that [`read_png`] would give
/// `path`, from its header alone.
pub fn png_info(path: &Path) -> Result<(u32, u32, u8), Error> {
    let reader = open_png(path)?;
    let (w, h) = (reader.info().width, reader.info().height);
    let sixteen = reader.output_color_type().1 == png::BitDepth::Sixteen;
    Ok((w, h, if sixteen { 16 } else { 8 }))
}

/// Reads an 8- or 16-bit PNG (grey, RGB or RGBA) as RGB.
pub fn read_png(path: &Path) -> Result<RgbImage, Error> {
    let corrupt = |e: png::DecodingError| corrupt_png(path, e);
    let mut reader = open_png(path)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| Error::bad_input(path, "PNG too large to decode"))?;
    let mut buf = vec![0u8; size];
    let info = reader.next_frame(&mut buf).map_err(corrupt)?;
    let (ct, depth) = reader.output_color_type();
    let channels = ct.samples();
    let sixteen = depth == png::BitDepth::Sixteen;
    // Straight from the decoder's bytes to RGB samples: no intermediate
    // buffer of all samples (it cost a frame's worth of fresh memory).
    let n = (info.width * info.height) as usize;
    let bytes = if sixteen { 2 } else { 1 };
    let data = &buf[..info.buffer_size()];
    let at = |px: &[u8], k: usize| -> u16 {
        if sixteen {
            u16::from_be_bytes([px[2 * k], px[2 * k + 1]])
        } else {
            px[k] as u16
        }
    };
    let mut pixels = Vec::with_capacity(n * 3);
    match channels {
        3 if !sixteen => pixels.extend(data.iter().take(n * 3).map(|&b| b as u16)),
        3 => pixels.extend(
            data.chunks_exact(2)
                .take(n * 3)
                .map(|b| u16::from_be_bytes([b[0], b[1]])),
        ),
        1 | 2 => {
            for px in data.chunks_exact(channels * bytes).take(n) {
                let v = at(px, 0);
                pixels.extend_from_slice(&[v, v, v]);
            }
        }
        _ => {
            for px in data.chunks_exact(channels * bytes).take(n) {
                pixels.extend_from_slice(&[at(px, 0), at(px, 1), at(px, 2)]);
            }
        }
    }
    Ok(RgbImage {
        width: info.width,
        height: info.height,
        bit_depth: if sixteen { 16 } else { 8 },
        pixels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn frame(bits: u8) -> Frame {
        let max = (1u32 << bits) - 1;
        let pixels = (0..3 * 8 * 4).map(|i| ((i * 37) as u32 % (max + 1)) as u16).collect();
        Frame {
            seq: 0,
            timestamp: Duration::ZERO,
            width: 8,
            height: 4,
            bit_depth: bits,
            pixels,
            reported: None,
        }
    }

    #[test]
    fn eight_and_sixteen_bit_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        for bits in [8u8, 10, 12, 16] {
            let f = frame(bits);
            let p = dir.path().join(format!("f{bits}.png"));
            write_frame_png(&p, &f).unwrap();
            let img = read_png(&p).unwrap();
            let shift = if bits <= 8 { 0 } else { 16 - bits as u32 };
            let back: Vec<u16> = img.pixels.iter().map(|&v| v >> shift).collect();
            assert_eq!(back, f.pixels, "bits {bits}");
        }
    }

    #[test]
    fn grey_grey_alpha_and_rgba_read_as_rgb_at_both_depths() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (5u32, 3u32);
        for (ct, ch) in [
            (png::ColorType::Grayscale, 1usize),
            (png::ColorType::GrayscaleAlpha, 2),
            (png::ColorType::Rgba, 4),
        ] {
            for sixteen in [false, true] {
                let n = (w * h) as usize;
                // Sample k of pixel p: a value that differs by pixel and channel.
                let value = |p: usize, k: usize| {
                    let (step, range) = if sixteen { (901, 65_536) } else { (5, 256) };
                    ((p * 7 + k * 3 + 1) * step % range) as u16
                };
                let mut bytes = Vec::new();
                for p in 0..n {
                    for k in 0..ch {
                        let v = value(p, k);
                        if sixteen {
                            bytes.extend_from_slice(&v.to_be_bytes());
                        } else {
                            bytes.push(v as u8);
                        }
                    }
                }
                let path = dir.path().join(format!("{ct:?}-{sixteen}.png"));
                let mut enc = png::Encoder::new(std::fs::File::create(&path).unwrap(), w, h);
                enc.set_color(ct);
                enc.set_depth(if sixteen {
                    png::BitDepth::Sixteen
                } else {
                    png::BitDepth::Eight
                });
                enc.write_header().unwrap().write_image_data(&bytes).unwrap();
                let img = read_png(&path).unwrap();
                assert_eq!(
                    (img.width, img.height, img.bit_depth),
                    (w, h, if sixteen { 16 } else { 8 })
                );
                let want: Vec<u16> = (0..n)
                    .flat_map(|p| {
                        let grey = ch < 3;
                        (0..3).map(move |c| value(p, if grey { 0 } else { c }))
                    })
                    .collect();
                assert_eq!(img.pixels, want, "{ct:?}, 16-bit {sixteen}");
            }
        }
    }

    #[test]
    fn corrupt_png_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.png");
        let mut bytes = encode_frame(&frame(8)).unwrap();
        bytes.truncate(bytes.len() / 2);
        std::fs::write(&p, &bytes).unwrap();
        let e = read_png(&p).unwrap_err().to_string();
        assert!(e.contains("bad.png") && e.contains("not a readable PNG"), "{e}");
    }
}
