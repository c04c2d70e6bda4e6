//! File input and output: atomic writes, PNG frames, EXIF, EXR.

pub mod atomic;
pub mod exif;
pub mod exr;
pub mod exr_compression;
pub mod exr_map;
pub mod links;
pub mod png;
pub mod rgbe;
