//! Cutting the ball out of a frame: a rectangle around the detected circle,
//! with the offset that maps its pixels (and its camera) back to the full
//! image.

use super::{check_image, WHAT};
use crate::error::Error;
use crate::geom::{CameraModel, Circle};
use crate::image::Image;

/// A rectangular cut-out of an image, with its offset in the full image.
#[derive(Clone, Debug, PartialEq)]
pub struct Crop {
    /// Column of the crop's pixel (0, 0) in the full image.
    pub x0: u32,
    /// Row of the crop's pixel (0, 0) in the full image.
    pub y0: u32,
    /// The cut-out pixels.
    pub image: Image<[f32; 3]>,
}

impl std::ops::Deref for Crop {
    type Target = Image<[f32; 3]>;
    fn deref(&self) -> &Image<[f32; 3]> {
        &self.image
    }
}

impl Crop {
    /// `c` (full-image pixels) in the crop's pixel coordinates.
    pub fn circle_to_crop(&self, c: &Circle) -> Circle {
        Circle {
            cx: c.cx - self.x0 as f64,
            cy: c.cy - self.y0 as f64,
            ..*c
        }
    }

    /// `c` (crop pixels) in the full image's pixel coordinates.
    pub fn circle_to_image(&self, c: &Circle) -> Circle {
        Circle {
            cx: c.cx + self.x0 as f64,
            cy: c.cy + self.y0 as f64,
            ..*c
        }
    }

    /// The camera model of the crop: the principal point shifted by the
    /// offset, the size the crop's (distortion is unchanged, being a function
    /// of normalised coordinates).
    pub fn camera(&self, cam: &CameraModel) -> CameraModel {
        CameraModel {
            cx: cam.cx - self.x0 as f64,
            cy: cam.cy - self.y0 as f64,
            width: self.width,
            height: self.height,
            ..cam.clone()
        }
    }
}

/// Cuts the square around `circle` plus `margin_px` out of the image,
/// clipped to the image. Errors when the image is malformed or the square
/// misses the image.
pub fn crop(img: &[[f32; 3]], width: u32, height: u32, circle: &Circle, margin_px: f64) -> Result<Crop, Error> {
    check_image(img, width, height)?;
    let half = circle.radius + margin_px.max(0.0);
    if !(half.is_finite() && circle.cx.is_finite() && circle.cy.is_finite()) {
        return Err(Error::invalid(WHAT, format!("cannot crop around {circle:?}")));
    }
    let x0 = (circle.cx - half).floor().max(0.0);
    let y0 = (circle.cy - half).floor().max(0.0);
    let x1 = (circle.cx + half).ceil().min(width as f64 - 1.0);
    let y1 = (circle.cy + half).ceil().min(height as f64 - 1.0);
    if x1 < x0 || y1 < y0 {
        return Err(Error::invalid(
            WHAT,
            format!("the circle {circle:?} lies outside the {width}×{height} image"),
        ));
    }
    let (x0, y0, w, h) = (x0 as u32, y0 as u32, (x1 - x0) as u32 + 1, (y1 - y0) as u32 + 1);
    let pixels = (y0..y0 + h)
        .flat_map(|y| (x0..x0 + w).map(move |x| (x, y)))
        .map(|(x, y)| img[(y * width + x) as usize])
        .collect();
    Ok(Crop {
        x0,
        y0,
        image: Image {
            width: w,
            height: h,
            pixels,
        },
    })
}
