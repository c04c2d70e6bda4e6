//! PIZ compression for the radiance writer, in parallel over blocks.
//!
//! PIZ (OpenEXR, `ImfPizCompressor.cpp`; "OpenEXR File Layout") codes a
//! block of 32 scan lines as 16-bit words, channel after channel (a 32-bit
//! sample is two words, low first):
//! 1. a bitmap of the word values present (0 always counts as present) and
//!    a table that renumbers them 0..k, so a sparse value set costs fewer
//!    wavelet bits;
//! 2. a 2-D Haar wavelet per channel and word plane, in place (`wav2Encode`:
//!    14-bit lifting where k < 2¹⁴, else modulo-2¹⁶);
//! 3. Huffman coding of all the words ([`super::huffman`]).
//!
//! The output is `min, max` (u16: the bitmap's first and last non-zero
//! byte), those bitmap bytes, the Huffman data's length (i32) and the data.
//! A block whose code is not smaller than its raw bytes is stored raw, as
//! OpenEXR does. Blocks are independent: they are coded on every core and
//! written in order, so the whole write scales with the cores, where the
//! `exr` crate's encoder spent most of its time building Huffman tables.

use std::io::{Seek, Write};

use exr::block::chunk::{Chunk, CompressedBlock, CompressedScanLineBlock};
use exr::block::writer::ChunksWriter;
use exr::meta::attribute::SampleType;
use exr::meta::Headers;
use exr::prelude::f16;
use rayon::prelude::*;

/// Scan lines per PIZ block.
const LINES: usize = 32;

/// One channel of the file by name, and where its samples come from.
pub(super) struct Plane<'a> {
    /// The channel's name.
    pub name: &'static str,
    /// Its samples.
    pub source: Source<'a>,
}

/// Where a channel's samples are, by pixel index (row-major).
pub(super) enum Source<'a> {
    /// Component `c` of each triple, divided by the scale.
    Triple(&'a [[f32; 3]], usize, f32),
    /// Small counts.
    Count(&'a [u8]),
}

impl Source<'_> {
    /// Pixels `range` as 16-bit words into `out`: one half float each
    /// (`half`), else the f32's low and high words.
    fn put_words(&self, range: std::ops::Range<usize>, half: bool, out: &mut [u16]) {
        fn put(values: impl Iterator<Item = f32>, half: bool, out: &mut [u16]) {
            if half {
                for (o, v) in out.iter_mut().zip(values) {
                    *o = f16::from_f32(v).to_bits();
                }
            } else {
                for (o, v) in out.chunks_exact_mut(2).zip(values) {
                    let b = v.to_bits();
                    (o[0], o[1]) = (b as u16, (b >> 16) as u16);
                }
            }
        }
        match self {
            // Dividing by 1 changes nothing: skip it.
            Source::Triple(v, c, s) if *s == 1.0 => put(v[range].iter().map(|p| p[*c]), half, out),
            Source::Triple(v, c, s) => put(v[range].iter().map(|p| p[*c] / s), half, out),
            Source::Count(v) => put(v[range].iter().map(|&n| f32::from(n)), half, out),
        }
    }
}

/// Writes the chunks of a PIZ scan-line image whose `headers` came from
/// the `exr` crate (one layer, these `planes` by name, all F32 or F16).
pub(super) fn write<W: Write + Seek>(out: W, headers: Headers, planes: &[Plane]) -> exr::error::UnitResult {
    let header = &headers[0];
    let (w, h) = (header.layer_size.x(), header.layer_size.y());
    let mut order = Vec::new();
    for c in &header.channels.list {
        let name = c.name.to_string();
        let Some(p) = planes.iter().find(|p| p.name == name) else {
            return Err(exr::error::Error::Invalid(format!("no data for channel {name}").into()));
        };
        let words = match c.sample_type {
            SampleType::F32 => 2,
            SampleType::F16 => 1,
            SampleType::U32 => return Err(exr::error::Error::NotSupported("u32 channels".into())),
        };
        order.push((p, words));
    }
    let blocks = h.div_ceil(LINES);
    // Batches of blocks are coded on every core while the previous batch
    // is written, in order, by this thread.
    let batch = 2 * rayon::current_num_threads().max(1);
    exr::block::write(out, headers, true, |_meta, writer| {
        let (tx, rx) = crossbeam_channel::bounded::<Vec<Vec<u8>>>(1);
        std::thread::scope(|scope| {
            let order = &order;
            scope.spawn(move || {
                for start in (0..blocks).step_by(batch) {
                    let coded: Vec<Vec<u8>> = (start..(start + batch).min(blocks))
                        .into_par_iter()
                        .map(|b| block(order, w, b * LINES, ((b + 1) * LINES).min(h)))
                        .collect();
                    // The writer stopped (an error): stop coding.
                    if tx.send(coded).is_err() {
                        return;
                    }
                }
            });
            let mut b = 0;
            for coded in rx {
                for bytes in coded {
                    let chunk = Chunk {
                        layer_index: 0,
                        compressed_block: CompressedBlock::ScanLine(CompressedScanLineBlock {
                            y_coordinate: (b * LINES) as i32,
                            compressed_pixels_le: bytes,
                        }),
                    };
                    writer.write_chunk(b, chunk)?;
                    b += 1;
                }
            }
            Ok(())
        })
    })
}

/// Lines `y0..y1` as the file stores them: PIZ, or raw where that is not
/// smaller.
fn block(order: &[(&Plane, usize)], w: usize, y0: usize, y1: usize) -> Vec<u8> {
    // The block's rows are contiguous pixels: each channel's in one run.
    let pixels = w * (y1 - y0);
    let mut words = vec![0u16; order.iter().map(|o| o.1).sum::<usize>() * pixels];
    let mut at = 0;
    for (p, n) in order {
        p.source
            .put_words(y0 * w..y1 * w, *n == 1, &mut words[at..at + n * pixels]);
        at += n * pixels;
    }
    let sizes: Vec<usize> = order.iter().map(|o| o.1).collect();
    match compress(&words, &sizes, w, y1 - y0) {
        Some(c) if c.len() < words.len() * 2 => c,
        _ => raw(&words, &sizes, w, y1 - y0),
    }
}

/// The raw (little-endian, line by line, channel by channel) bytes of a
/// block held channel by channel.
fn raw(words: &[u16], sizes: &[usize], w: usize, lines: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(words.len() * 2);
    for y in 0..lines {
        let mut start = 0;
        for &n in sizes {
            let row = &words[start + y * w * n..start + (y + 1) * w * n];
            out.extend(row.iter().flat_map(|v| v.to_le_bytes()));
            start += w * n * lines;
        }
    }
    out
}

/// PIZ-codes a block held channel by channel (`sizes`: words per sample of
/// each channel), `w` × `lines` pixels. `None` if the Huffman coder cannot.
pub(super) fn compress(words: &[u16], sizes: &[usize], w: usize, lines: usize) -> Option<Vec<u8>> {
    // Two interleaved bitmaps, OR-ed: consecutive words set bits in
    // different bytes, not one byte's store and reload in a chain.
    let mut maps = vec![[0u8; 2]; 1 << 13];
    let pairs = words.chunks_exact(2);
    if let [v] = pairs.remainder() {
        maps[(v >> 3) as usize][0] |= 1 << (v & 7);
    }
    for p in pairs {
        maps[(p[0] >> 3) as usize][0] |= 1 << (p[0] & 7);
        maps[(p[1] >> 3) as usize][1] |= 1 << (p[1] & 7);
    }
    let mut bitmap: Vec<u8> = maps.iter().map(|m| m[0] | m[1]).collect();
    bitmap[0] &= !1;
    let first = bitmap.iter().position(|&b| b != 0);
    let last = bitmap.iter().rposition(|&b| b != 0);
    let mut lut = vec![0u16; 1 << 16];
    let mut k = 0u32;
    for (i, l) in lut.iter_mut().enumerate() {
        if i == 0 || bitmap[i >> 3] & (1 << (i & 7)) != 0 {
            *l = k as u16;
            k += 1;
        }
    }
    let max = (k - 1) as u16;
    let mut tmp: Vec<u16> = words.iter().map(|&v| lut[v as usize]).collect();
    let mut start = 0;
    for &n in sizes {
        let plane = &mut tmp[start..start + w * n * lines];
        for j in 0..n {
            wavelet_encode(plane, j, w, n, lines, w * n, max);
        }
        start += w * n * lines;
    }
    let huff = super::huffman::compress(&tmp)?;
    let mut out = Vec::with_capacity(huff.len() + 8200);
    // No value but 0: OpenEXR writes min 8191 > max 0 and no bitmap; the
    // `exr` crate writes 0, 0 and one zero byte. Both decode the same; the
    // crate's form keeps the two writers' bytes equal.
    let (a, b) = (first.unwrap_or(0), last.unwrap_or(0));
    out.extend((a as u16).to_le_bytes());
    out.extend((b as u16).to_le_bytes());
    out.extend(&bitmap[a..=b]);
    out.extend((huff.len() as i32).to_le_bytes());
    out.extend(huff);
    Some(out)
}

/// One lifting step on 14-bit values: mean and difference (OpenEXR `wenc14`).
#[inline(always)]
fn wenc14(a: u16, b: u16) -> (u16, u16) {
    let (a, b) = (i32::from(a as i16), i32::from(b as i16));
    (((a + b) >> 1) as u16, (a - b) as u16)
}

/// The same modulo 2¹⁶, for values that need all 16 bits (`wenc16`).
#[inline(always)]
fn wenc16(a: u16, b: u16) -> (u16, u16) {
    let ao = (i32::from(a) + (1 << 15)) & 0xffff;
    let b = i32::from(b);
    let mut m = (ao + b) >> 1;
    let d = ao - b;
    if d < 0 {
        m = (m + (1 << 15)) & 0xffff;
    }
    (m as u16, (d & 0xffff) as u16)
}

/// OpenEXR's `wav2Encode` on the `nx` × `ny` values at `base + x·ox + y·oy`
/// of `buf`, whose largest value is `max`: a Haar pyramid, each level
/// pairing values `p` apart in x and y and keeping means at the even ones,
/// with 1-D steps for an odd last column or row.
fn wavelet_encode(buf: &mut [u16], base: usize, nx: usize, ox: usize, ny: usize, oy: usize, max: u16) {
    if max < (1 << 14) {
        wavelet_with(buf, base, nx, ox, ny, oy, wenc14);
    } else {
        wavelet_with(buf, base, nx, ox, ny, oy, wenc16);
    }
}

/// [`wavelet_encode`] with one lifting step, inlined.
#[inline(always)]
fn wavelet_with(
    buf: &mut [u16],
    base: usize,
    nx: usize,
    ox: usize,
    ny: usize,
    oy: usize,
    enc: impl Fn(u16, u16) -> (u16, u16),
) {
    let n = nx.min(ny);
    let (mut p, mut p2) = (1usize, 2usize);
    while p2 <= n {
        let (oy1, oy2, ox1, ox2) = (oy * p, oy * p2, ox * p, ox * p2);
        let mut py = base;
        let ey = base + oy * (ny - p2);
        while py <= ey {
            let mut px = py;
            let ex = py + ox * (nx - p2);
            while px <= ex {
                let (p01, p10) = (px + ox1, px + oy1);
                let p11 = p10 + ox1;
                let (i00, i01) = enc(buf[px], buf[p01]);
                let (i10, i11) = enc(buf[p10], buf[p11]);
                (buf[px], buf[p10]) = enc(i00, i10);
                (buf[p01], buf[p11]) = enc(i01, i11);
                px += ox2;
            }
            if nx & p != 0 {
                let p10 = px + oy1;
                (buf[px], buf[p10]) = enc(buf[px], buf[p10]);
            }
            py += oy2;
        }
        if ny & p != 0 {
            let mut px = py;
            let ex = py + ox * (nx - p2);
            while px <= ex {
                let p01 = px + ox1;
                (buf[px], buf[p01]) = enc(buf[px], buf[p01]);
                px += ox2;
            }
        }
        p = p2;
        p2 <<= 1;
    }
}
