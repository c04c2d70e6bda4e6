//! The live loop's frames for display: the side-by-side radiance (after the
//! lens pre-distortion, in the video's linear units) back into 8-bit codes
//! through each eye's measured response at the frame's effective exposure —
//! the inverse of the linearisation the video went through on its way in.
//! `render --live`'s PNGs and `view --live`'s window both show these codes.

use crate::error::Error;
use crate::hdr::Response;

/// Each eye's inverse response at one exposure, ready to encode frames.
#[derive(Clone, Debug)]
pub struct DisplayEncoder {
    /// Per eye, per code: the radiance of each channel that gives the code.
    tables: [Vec<[f64; 3]>; 2],
}

impl DisplayEncoder {
    /// The encoder for `responses` (left, right) at `exposure_s` (the
    /// effective exposure: time × gain, seconds).
    pub fn new(responses: &[Response; 2], exposure_s: f64) -> DisplayEncoder {
        let exposure = if exposure_s.is_finite() && exposure_s > 0.0 {
            exposure_s
        } else {
            f64::MIN_POSITIVE
        };
        DisplayEncoder {
            tables: [0, 1].map(|e| {
                let r = &responses[e];
                let mid = (r.codes() / 2) as f64;
                (0..r.codes())
                    .map(|z| std::array::from_fn(|c| mid * r.exposure(c, z as u16) / exposure))
                    .collect()
            }),
        }
    }

    /// One channel's value of eye `e` as an 8-bit code: the code whose
    /// radiance is nearest (the response is monotone), scaled to 0..=255.
    fn code(&self, e: usize, c: usize, x: f32) -> u8 {
        let table = &self.tables[e];
        let x = x as f64;
        let i = table.partition_point(|t| t[c] < x);
        let i = match i {
            0 => 0,
            i if i >= table.len() => table.len() - 1,
            i if (table[i][c] - x).abs() < (x - table[i - 1][c]).abs() => i,
            i => i - 1,
        };
        (i * 255 / (table.len() - 1).max(1)) as u8
    }

    /// The side-by-side frame `image` (2·`eye_width` × `height` RGBA
    /// radiance, left eye first) as 8-bit RGB of the same size, each half
    /// through its eye's response.
    pub fn encode(&self, image: &[[f32; 4]], eye_width: usize, height: usize) -> Result<Vec<u8>, Error> {
        let w2 = 2 * eye_width;
        if image.len() != w2 * height {
            return Err(Error::invalid(
                "the side-by-side frame",
                format!("{} pixels, not 2×{eye_width}×{height}", image.len()),
            ));
        }
        let mut bytes = Vec::with_capacity(w2 * height * 3);
        for row in image.chunks_exact(w2.max(1)) {
            for (x, p) in row.iter().enumerate() {
                let e = usize::from(x >= eye_width);
                bytes.extend([self.code(e, 0, p[0]), self.code(e, 1, p[1]), self.code(e, 2, p[2])]);
            }
        }
        Ok(bytes)
    }
}

/// `image` (the side-by-side radiance) as 8-bit RGB through `responses` at
/// `exposure_s`: [`DisplayEncoder::encode`] in one call.
pub fn encode_side_by_side(
    image: &[[f32; 4]],
    eye_size: (u32, u32),
    responses: &[Response; 2],
    exposure_s: f64,
) -> Result<Vec<u8>, Error> {
    DisplayEncoder::new(responses, exposure_s).encode(image, eye_size.0 as usize, eye_size.1 as usize)
}

/// Eye `eye`'s half (0 left, 1 right) of a side-by-side 8-bit RGB frame of
/// 2·`eye_width` × `height`.
pub fn eye_half(rgb: &[u8], eye_width: usize, height: usize, eye: usize) -> Vec<u8> {
    let row = 2 * eye_width * 3;
    rgb.chunks_exact(row.max(1))
        .take(height)
        .flat_map(|r| &r[eye * eye_width * 3..(eye + 1) * eye_width * 3])
        .copied()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_linear_response_encodes_radiance_back_to_its_code_in_each_eye() {
        let r = Response::linear(8);
        // Code z of a linear response is radiance z / 128 · 128 / T = z / T.
        let t = 0.5;
        let enc = DisplayEncoder::new(&[r.clone(), r], t);
        let (w, h) = (3, 2);
        let image: Vec<[f32; 4]> = (0..2 * w * h)
            .map(|i| {
                let z = (i * 20 + 10) as f32;
                [z / t as f32, 0.0, 1e9, 1.0]
            })
            .collect();
        let rgb = enc.encode(&image, w, h).unwrap();
        for (i, p) in rgb.chunks_exact(3).enumerate() {
            assert_eq!(p, [(i * 20 + 10) as u8, 0, 255], "pixel {i}");
        }
        let right = eye_half(&rgb, w, h, 1);
        assert_eq!(right.len(), w * h * 3);
        assert_eq!(&right[..3], &rgb[3 * w..3 * w + 3]);
        assert!(enc.encode(&image[1..], w, h).is_err());
    }
}
