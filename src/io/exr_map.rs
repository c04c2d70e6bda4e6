//! Environment and illumination maps as OpenEXR: RGB f32, ZIP, with a
//! `lightprobe.description` text attribute saying what the texels are
//! (radiance, E/π, a lobe-filtered radiance), written atomically. Read back
//! with [`super::exr::read_latlong`].

use std::path::Path;

use exr::prelude::{
    AttributeValue, Blocks, Compression, Encoding, Image, Layer, LayerAttributes, LineOrder, SpecificChannels, Text,
    WritableImage,
};

use crate::error::Error;

/// The attribute that describes a map's texels.
pub const ATTR_DESCRIPTION: &str = "lightprobe.description";

/// Writes `map` (any 2D RGB map: lat-long, cube cross, sphere map) as an RGB
/// f32 EXR. Refuses non-finite texels.
pub fn write_map_exr(path: &Path, map: &crate::image::Image<[f32; 3]>, description: &str) -> Result<(), Error> {
    if map.pixels.len() != (map.width * map.height) as usize {
        return Err(Error::bad_input(path, "map size does not match its data"));
    }
    if let Some(i) = map.pixels.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(Error::bad_input(
            path,
            format!("refusing to write: texel {i} is {:?}", map.pixels[i]),
        ));
    }
    let mut attributes = LayerAttributes::default();
    attributes.other.insert(
        Text::from(ATTR_DESCRIPTION),
        AttributeValue::Text(Text::from_slice_unchecked(description.as_bytes())),
    );
    let encoding = Encoding {
        compression: Compression::ZIP16,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let w = map.width as usize;
    let channels = SpecificChannels::rgb(|pos: exr::math::Vec2<usize>| {
        let p = map.pixels[pos.y() * w + pos.x()];
        (p[0], p[1], p[2])
    });
    let image = Image::from_layer(Layer::new(
        (map.width as usize, map.height as usize),
        attributes,
        encoding,
        channels,
    ));
    let encode = |e: exr::error::Error| std::io::Error::other(format!("cannot encode OpenEXR: {e}"));
    crate::io::atomic::write_atomic_with(path, |out| image.write().to_buffered(out).map_err(encode))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_round_trip_through_exr() {
        let map = crate::envmap::LatLongMap::new(8, 4, (0..32).map(|i| [i as f32, 0.5, 1e4]).collect());
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.exr");
        write_map_exr(&p, &map, "test").unwrap();
        let back = super::super::exr::read_latlong(&p).unwrap();
        assert_eq!(back.pixels, map.pixels);
        let mut bad = map.clone();
        bad.pixels[3][1] = f32::NAN;
        assert!(write_map_exr(&p, &bad, "x")
            .unwrap_err()
            .to_string()
            .contains("refusing"));
    }
}
