//! The image types every stage shares (ground level: no stage below it).
//!
//! - [`Image`]: the one generic image, `width × height` pixels of any type,
//!   row-major from the top, in `pixels`. The typed images are built on it:
//!   the 8-bit grey views OpenCV detects in are [`Gray8`] = `Image<u8>`.
//! - [`Target`]: a printed planar target (board, marker) as reflectance over
//!   its plane, for the simulator to lay on a card ([`target`]).
//! - [`Frame`]: one image from a camera, RGB-interleaved codes with the
//!   sequence number, timestamp and what the device reported.
//! - [`RgbImage`]: camera codes read back from a file (8 or 16 bits).
//! - [`RadianceMap`]: the merged radiance with its variance, frame counts and
//!   bound flags (the HDR stage's output, the probe stage's input).

mod frame;
pub mod radiance;
mod rgb;
pub mod target;

pub use frame::{Frame, ReportedExposure};
pub use radiance::{RadianceMap, RadianceMeta, FLAG_CLIPPED, FLAG_DARK, FLAG_OUTLIER};
pub use rgb::RgbImage;
pub use target::{grey_of, luma601, Gray8, ImageTarget, Target};

/// A `width × height` image of `P`, row-major from the top row: pixel
/// (x, y) is `pixels[y · width + x]` (camera pixel coordinates: the centre
/// of pixel (0, 0) is at (0, 0)).
#[derive(Clone, Debug, PartialEq)]
pub struct Image<P> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width × height` pixels.
    pub pixels: Vec<P>,
}

impl<P> Image<P> {
    /// An image from its pixels; `None` unless there are `width × height`.
    pub fn from_pixels(width: u32, height: u32, pixels: Vec<P>) -> Option<Self> {
        (pixels.len() == width as usize * height as usize).then_some(Image { width, height, pixels })
    }

    /// An image whose pixel (x, y) is `f(x, y)`.
    pub fn from_fn(width: u32, height: u32, mut f: impl FnMut(u32, u32) -> P) -> Self {
        let pixels = (0..height)
            .flat_map(|y| (0..width).map(move |x| (x, y)))
            .map(|(x, y)| f(x, y))
            .collect();
        Image { width, height, pixels }
    }

    /// The index of pixel (x, y) in [`Image::pixels`].
    pub fn index(&self, x: u32, y: u32) -> usize {
        y as usize * self.width as usize + x as usize
    }

    /// Pixel (x, y); `None` outside the image.
    pub fn get(&self, x: u32, y: u32) -> Option<&P> {
        (x < self.width && y < self.height).then(|| &self.pixels[self.index(x, y)])
    }

    /// Row `y`.
    pub fn row(&self, y: u32) -> &[P] {
        let w = self.width as usize;
        &self.pixels[y as usize * w..(y as usize + 1) * w]
    }
}

impl<P: Clone> Image<P> {
    /// An image with every pixel `p`.
    pub fn filled(width: u32, height: u32, p: P) -> Self {
        Image {
            width,
            height,
            pixels: vec![p; width as usize * height as usize],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixels_are_row_major_from_the_top() {
        let img = Image::from_fn(3, 2, |x, y| 10 * y + x);
        assert_eq!(img.pixels, vec![0, 1, 2, 10, 11, 12]);
        assert_eq!(img.get(2, 1), Some(&12));
        assert_eq!(img.get(3, 0), None);
        assert_eq!(img.get(0, 2), None);
        assert_eq!(img.row(1), &[10, 11, 12]);
        assert_eq!(img.index(1, 1), 4);
        assert_eq!(Image::filled(2, 2, 7u8).pixels, vec![7; 4]);
        assert!(Image::from_pixels(2, 2, vec![0u8; 3]).is_none());
        assert_eq!(Image::from_pixels(2, 1, vec![1u8, 2]).unwrap().row(0), &[1, 2]);
    }
}
