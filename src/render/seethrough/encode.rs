//! The live loop's frames for display: the side-by-side radiance (after the
//! lens pre-distortion, in the video's linear units) back into 8-bit codes
//! through each eye's measured response at the frame's effective exposure —
//! the inverse of the linearisation the video went through on its way in.
//! `render --live`'s PNGs and `view --live`'s window both show these codes.

use rayon::prelude::*;

use crate::error::Error;
use crate::hdr::Response;

/// Each eye's inverse response at one exposure, ready to encode frames.
#[derive(Clone, Debug)]
pub struct DisplayEncoder {
    /// Per eye, per channel: the radiances halfway between neighbouring
    /// codes, ascending (the response is monotone): a value's code is the
    /// number of cuts below it — the code of the nearest radiance.
    cuts: [[Vec<f64>; 3]; 2],
    /// Per eye: code → 8-bit.
    bytes: [Vec<u8>; 2],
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
        let cuts = [0, 1].map(|e| {
            let r = &responses[e];
            let mid = (r.codes() / 2) as f64;
            std::array::from_fn(|c| {
                let x = |z: usize| mid * r.exposure(c, z as u16) / exposure;
                (1..r.codes()).map(|z| 0.5 * (x(z - 1) + x(z))).collect()
            })
        });
        let bytes = [0, 1].map(|e| {
            let n = responses[e].codes();
            (0..n).map(|i| (i * 255 / (n - 1).max(1)) as u8).collect()
        });
        DisplayEncoder { cuts, bytes }
    }

    /// One channel's value of eye `e` as an 8-bit code (NaN: 0).
    fn code(&self, e: usize, c: usize, x: f32) -> u8 {
        let x = x as f64;
        let i = self.cuts[e][c].partition_point(|m| *m < x);
        self.bytes[e][i]
    }

    /// The side-by-side frame `image` (2·`eye_width` × `height` RGBA
    /// radiance, left eye first) as 8-bit RGB of the same size, each half
    /// through its eye's response (rows in parallel).
    pub fn encode(&self, image: &[[f32; 4]], eye_width: usize, height: usize) -> Result<Vec<u8>, Error> {
        let w2 = 2 * eye_width;
        if image.len() != w2 * height {
            return Err(Error::invalid(
                "the side-by-side frame",
                format!("{} pixels, not 2×{eye_width}×{height}", image.len()),
            ));
        }
        let mut bytes = vec![0u8; w2 * height * 3];
        if w2 == 0 {
            return Ok(bytes);
        }
        bytes
            .par_chunks_exact_mut(w2 * 3)
            .zip(image.par_chunks_exact(w2))
            .for_each(|(out, row)| {
                for (x, (o, p)) in out.chunks_exact_mut(3).zip(row).enumerate() {
                    let e = usize::from(x >= eye_width);
                    o.copy_from_slice(&[self.code(e, 0, p[0]), self.code(e, 1, p[1]), self.code(e, 2, p[2])]);
                }
            });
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

    #[test]
    fn each_value_gets_the_code_of_the_nearest_radiance() {
        // A gamma curve in one eye, 10 bits in the other.
        let responses = [Response::from_inverse(8, |y| y.powf(2.2)), Response::linear(10)];
        let t = 0.008 * 8.0;
        let enc = DisplayEncoder::new(&responses, t);
        let values: Vec<f32> = (0..400).map(|i| (i as f32 * 0.37).powi(2) * 0.01).collect();
        let image: Vec<[f32; 4]> = values.iter().map(|&v| [v, v * 0.5, v * 2.0, 1.0]).collect();
        let rgb = enc.encode(&image, 200, 1).unwrap();
        for (k, (p, px)) in image.iter().zip(rgb.chunks_exact(3)).enumerate() {
            let r = &responses[usize::from(k >= 200)];
            let mid = (r.codes() / 2) as f64;
            for c in 0..3 {
                let x = p[c] as f64;
                let nearest = (0..r.codes())
                    .min_by(|&a, &b| {
                        let d = |z: usize| (mid * r.exposure(c, z as u16) / t - x).abs();
                        d(a).total_cmp(&d(b))
                    })
                    .unwrap();
                assert_eq!(px[c] as usize, nearest * 255 / (r.codes() - 1), "pixel {k} channel {c}");
            }
        }
    }
}
