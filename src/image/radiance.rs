//! The merged radiance map: RGB radiance (f32, linear), per-pixel variance,
//! the number of frames used, and bound flags.
//!
//! Units: camera digital number per second at gain 1 (the relative exposure
//! exp(g(z)) per second of effective exposure), unless an absolute
//! calibration is applied. Colour is the camera's RGB.

/// Flag bit: clipped in every frame; the value is a lower bound.
pub const FLAG_CLIPPED: u8 = 1;
/// Flag bit: dark in every frame; the value is an upper bound.
pub const FLAG_DARK: u8 = 2;
/// Flag bit: some frame disagreed with the others beyond its noise here
/// and was left out of the estimate.
pub const FLAG_OUTLIER: u8 = 4;

/// A radiance map with its uncertainty.
#[derive(Clone, Debug, PartialEq)]
pub struct RadianceMap {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// RGB radiance, row-major (the pixels).
    pub pixels: Vec<[f32; 3]>,
    /// Variance of each channel's estimate.
    pub variance: Vec<[f32; 3]>,
    /// Frames used (the smallest count over the channels).
    pub valid: Vec<u8>,
    /// [`FLAG_CLIPPED`] | [`FLAG_DARK`] (set when any channel is bounded).
    pub flags: Vec<u8>,
    /// Metadata recorded with the map (units, exposures, camera id).
    pub meta: RadianceMeta,
}

/// What the EXR attributes record.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RadianceMeta {
    /// Unit string, e.g. "camera DN per second at gain 1".
    pub units: String,
    /// Effective exposures (seconds × gain × ND transmission) of the frames.
    pub exposures_s: Vec<f64>,
    /// Camera id.
    pub camera_id: String,
    /// Per frame: its observations (pixel channels) left out as outliers,
    /// and its observations the merge used or tested. Empty where none was
    /// left out, or the merge did not test (the streaming merge, used for
    /// stacks over 768 MB decoded; a map read from a file).
    pub outliers: Vec<(u64, u64)>,
}

impl RadianceMap {
    /// A map of the given size filled with zeros (for builders and tests).
    pub fn zeros(width: u32, height: u32) -> Self {
        let n = (width * height) as usize;
        RadianceMap {
            width,
            height,
            pixels: vec![[0.0; 3]; n],
            variance: vec![[0.0; 3]; n],
            valid: vec![0; n],
            flags: vec![0; n],
            meta: RadianceMeta::default(),
        }
    }

    /// NaN/inf/negative audit: the first offending pixel and what is wrong
    /// with it, or `None` if the map is clean.
    pub fn audit(&self) -> Option<(usize, String)> {
        use rayon::prelude::*;
        // A parallel, branch-free scan finds the first bad pixel; then name
        // what is wrong with it.
        let clean = |x: &f32| x.is_finite() & (*x >= 0.0);
        let i = self
            .pixels
            .par_iter()
            .zip(&self.variance)
            .position_first(|(p, v)| !p.iter().chain(v).fold(true, |ok, x| ok & clean(x)))?;
        let (p, v) = (self.pixels[i], self.variance[i]);
        (0..3).find_map(|c| {
            if !clean(&p[c]) {
                Some((i, format!("radiance[{c}] = {}", p[c])))
            } else if !clean(&v[c]) {
                Some((i, format!("variance[{c}] = {}", v[c])))
            } else {
                None
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn audit_names_the_first_bad_pixel_in_raster_order() {
        let mut m = RadianceMap::zeros(300, 200);
        assert_eq!(m.audit(), None);
        m.variance[50_000][2] = f32::NAN;
        m.pixels[40_000][1] = -1.0;
        m.pixels[45_000][0] = f32::INFINITY;
        assert_eq!(m.audit(), Some((40_000, "radiance[1] = -1".into())));
        m.pixels[40_000][1] = -0.0; // −0 is not negative
        assert_eq!(m.audit(), Some((45_000, "radiance[0] = inf".into())));
        m.pixels[45_000][0] = 1.0;
        assert_eq!(m.audit(), Some((50_000, "variance[2] = NaN".into())));
    }
}
