//! The EXR compressions offered for radiance maps ([`super::exr`]).

use exr::prelude::Compression;

/// The lossless compressions offered for radiance maps: write time against
/// file size (measured in the README: PIZ is the smallest, RLE and none
/// the fastest).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExrCompression {
    /// Wavelet + Huffman (the default).
    #[default]
    Piz,
    /// Deflate over 16 scanlines.
    Zip,
    /// Run lengths.
    Rle,
    /// Uncompressed.
    None,
}

impl std::str::FromStr for ExrCompression {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "piz" => Ok(ExrCompression::Piz),
            "zip" => Ok(ExrCompression::Zip),
            "rle" => Ok(ExrCompression::Rle),
            "none" => Ok(ExrCompression::None),
            _ => Err(format!("unknown EXR compression {s:?}: use piz, zip, rle or none")),
        }
    }
}

impl ExrCompression {
    /// The `exr` crate's value.
    pub fn to_exr(self) -> Compression {
        match self {
            ExrCompression::Piz => Compression::PIZ,
            ExrCompression::Zip => Compression::ZIP16,
            ExrCompression::Rle => Compression::RLE,
            ExrCompression::None => Compression::Uncompressed,
        }
    }
}
