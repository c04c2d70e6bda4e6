//! Printed planar targets — a calibration board, an ArUco marker, any card —
//! as reflectance over the plane z = 0 of their own frame, and 8-bit grey
//! images, the form OpenCV detects in.
//!
//! The calibration stage says what its board looks like ([`Target`] for
//! `calib::board::Board`), the tracker what its marker looks like
//! ([`ImageTarget`] from `track::marker_texture`); the simulator's scene
//! lays them on cards and traces them. Ground level, so that no stage has to
//! know the simulator to describe its own target.

use glam::DVec2;

use super::Image;

/// An 8-bit greyscale image (the views OpenCV detects boards and markers in).
pub type Gray8 = Image<u8>;

/// Grey from RGB exactly as OpenCV's `IMREAD_GRAYSCALE` / `cvtColor`
/// computes it: BT.601 weights in 14-bit fixed point, rounded.
pub fn luma601(r: u32, g: u32, b: u32) -> u32 {
    (r * 4899 + g * 9617 + b * 1868 + 8192) >> 14
}

/// The 8-bit grey of RGB-interleaved camera codes of `bit_depth` bits (a
/// [`super::Frame`]'s or an [`super::RgbImage`]'s): each code taken to 8
/// bits by its top bits, then [`luma601`], as OpenCV would see the image.
pub fn grey_of(width: u32, height: u32, bit_depth: u8, pixels: &[u16]) -> Gray8 {
    let shift = bit_depth.saturating_sub(8);
    Gray8 {
        width,
        height,
        pixels: pixels
            .chunks_exact(3)
            .map(|p| (luma601((p[0] >> shift) as u32, (p[1] >> shift) as u32, (p[2] >> shift) as u32)).min(255) as u8)
            .collect(),
    }
}

/// Anything with a reflectance over the plane z = 0 of its own frame.
pub trait Target: Sync + Send {
    /// Reflectance in [0, 1] at (x, y) metres, `None` off the target.
    fn reflectance(&self, x: f64, y: f64) -> Option<f32>;
}

/// A greyscale texture laid on the plane: target point (x, y) falls in
/// texture cell floor(a ⊙ (x, y) + c), with a = `px_per_metre` (signed, so
/// an axis may flip) and c = `offset_px`. Used for textures OpenCV draws
/// (ChArUco boards, ArUco markers).
#[derive(Clone, Debug)]
pub struct ImageTarget {
    /// The texture.
    pub image: Gray8,
    /// Texture pixels per metre along x and y (negative: flipped).
    pub px_per_metre: DVec2,
    /// Texture position of the target's origin, in pixels from the texture's outer corner.
    pub offset_px: DVec2,
    /// Reflectance of texture value 0 and of 255.
    pub black_white: (f32, f32),
}

impl Target for ImageTarget {
    fn reflectance(&self, x: f64, y: f64) -> Option<f32> {
        let i = (self.px_per_metre.x * x + self.offset_px.x).floor();
        let j = (self.px_per_metre.y * y + self.offset_px.y).floor();
        if i < 0.0 || j < 0.0 || i >= self.image.width as f64 || j >= self.image.height as f64 {
            return None;
        }
        let v = self.image.pixels[j as usize * self.image.width as usize + i as usize] as f32 / 255.0;
        let (b, w) = self.black_white;
        Some(b + (w - b) * v)
    }
}

impl ImageTarget {
    /// The target's extent in its own frame, ((x₀, x₁), (y₀, y₁)) metres.
    pub fn extent(&self) -> ((f64, f64), (f64, f64)) {
        let edge = |a: f64, c: f64, n: u32| {
            let (p, q) = (-c / a, (n as f64 - c) / a);
            (p.min(q), p.max(q))
        };
        (
            edge(self.px_per_metre.x, self.offset_px.x, self.image.width),
            edge(self.px_per_metre.y, self.offset_px.y, self.image.height),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn luma_matches_opencv_weights() {
        assert_eq!(luma601(255, 255, 255), 255);
        assert_eq!(luma601(0, 0, 0), 0);
        // 0.299·100 + 0.587·50 + 0.114·200 = 82.05.
        assert_eq!(luma601(100, 50, 200), 82);
        // 12-bit codes: their top 8 bits.
        let g = grey_of(2, 1, 12, &[4095, 4095, 4095, 1600, 800, 3200]);
        assert_eq!(g.pixels, vec![255, 82]);
    }

    #[test]
    fn texture_lookup_flips_and_bounds() {
        // 2 × 2 texture, 10 px per metre, y flipped, origin at the centre.
        let t = ImageTarget {
            image: Image {
                width: 2,
                height: 2,
                pixels: vec![0, 255, 255, 0],
            },
            px_per_metre: DVec2::new(10.0, -10.0),
            offset_px: DVec2::new(1.0, 1.0),
            black_white: (0.1, 0.9),
        };
        // (−0.05, +0.05) is the top-left texel (0): black.
        assert_eq!(t.reflectance(-0.05, 0.05), Some(0.1));
        assert_eq!(t.reflectance(0.05, 0.05), Some(0.9));
        assert_eq!(t.reflectance(0.05, -0.05), Some(0.1));
        assert_eq!(t.reflectance(0.15, 0.0), None);
        let ((x0, x1), (y0, y1)) = t.extent();
        assert!((x0 + 0.1).abs() < 1e-12 && (x1 - 0.1).abs() < 1e-12);
        assert!((y0 + 0.1).abs() < 1e-12 && (y1 - 0.1).abs() < 1e-12);
    }
}
