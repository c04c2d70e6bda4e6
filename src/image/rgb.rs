//! Camera codes read back from a file: RGB interleaved, with their bit depth.

/// An image read back from disk: RGB samples and their bit depth (8 or 16).
#[derive(Debug, Clone)]
pub struct RgbImage {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// 8 or 16.
    pub bit_depth: u8,
    /// RGB interleaved samples.
    pub pixels: Vec<u16>,
}
