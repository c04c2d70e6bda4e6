//! OpenEXR input (crate `exr`): RGB radiance maps as `f32`.
//!
//! Compression support follows the `exr` crate; a file it cannot decode
//! (historically DWAA/DWAB) gets an error that names the compression and the
//! fix (re-save as ZIP or PIZ, e.g. `oiiotool in.exr --compression zip -o out.exr`).

use std::path::Path;

use exr::prelude::{read_first_rgba_layer_from_file, Compression, MetaData};

use crate::envmap::LatLongMap;
use crate::error::Error;

/// Reads the first RGB(A) layer of an EXR as a lat-long map (alpha ignored).
/// Non-finite or negative texels are reported as errors: a radiance map with
/// them is corrupt.
pub fn read_latlong(path: &Path) -> Result<LatLongMap, Error> {
    let meta = MetaData::read_from_file(path, false).map_err(|e| exr_error(path, None, e))?;
    let compression = meta.headers.first().map(|h| h.compression);
    let image = read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), vec![[0f32; 3]; res.width() * res.height()]),
        |(w, px): &mut (usize, Vec<[f32; 3]>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            px[pos.y() * *w + pos.x()] = [r, g, b];
        },
    )
    .map_err(|e| exr_error(path, compression, e))?;
    let size = image.layer_data.size;
    let (_, data) = image.layer_data.channel_data.pixels;
    if let Some(bad) = data.iter().position(|p| p.iter().any(|v| !v.is_finite() || *v < 0.0)) {
        return Err(Error::bad_input(
            path,
            format!(
                "texel ({}, {}) is {:?}: radiance must be finite and non-negative",
                bad % size.width(),
                bad / size.width(),
                data[bad]
            ),
        ));
    }
    Ok(LatLongMap {
        width: size.width() as u32,
        height: size.height() as u32,
        data,
    })
}

fn exr_error(path: &Path, compression: Option<Compression>, e: exr::error::Error) -> Error {
    match (compression, &e) {
        (_, exr::error::Error::Io(io)) if io.kind() == std::io::ErrorKind::NotFound => {
            Error::bad_input(path, "no such file")
        }
        (Some(c @ (Compression::DWAA(_) | Compression::DWAB(_))), _) => Error::bad_input(
            path,
            format!("EXR uses {c} compression, which this build cannot decode ({e}); re-save it with ZIP or PIZ compression"),
        ),
        _ => Error::bad_input(path, format!("not a readable OpenEXR file: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_shared_envmap() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/envmaps/courtyard.exr");
        assert!(
            p.exists(),
            "shared test data missing: {} (see ../shared/data/README.md)",
            p.display()
        );
        let m = read_latlong(&p).unwrap();
        assert_eq!((m.width, m.height), (1024, 512));
        let peak = m.peak();
        assert!((40.0..70.0).contains(&peak), "courtyard peaks near 55, got {peak}");
    }

    #[test]
    fn garbage_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.exr");
        std::fs::write(&p, b"not an exr at all").unwrap();
        let e = read_latlong(&p).unwrap_err().to_string();
        assert!(e.contains("x.exr") && e.contains("OpenEXR"), "{e}");
    }
}
