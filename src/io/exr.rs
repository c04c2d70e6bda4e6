//! OpenEXR input and output (crate `exr`).
//!
//! - [`read_latlong`]: the first RGB(A) layer of any EXR as a lat-long map.
//! - [`write_radiance_exr`] / [`read_radiance_exr`]: a merged
//!   [`RadianceMap`] with the crate's HDR channel layout (DESIGN.md,
//!   "HDR EXR channels"): `R`, `G`, `B` (radiance), `variance.R`,
//!   `variance.G`, `variance.B`, `valid` (frames used) and `flags`
//!   ([`FLAG_CLIPPED`](crate::image::FLAG_CLIPPED) = 1: clipped in
//!   every frame, the value is a lower bound;
//!   [`FLAG_DARK`](crate::image::FLAG_DARK) = 2: dark in every frame,
//!   an upper bound; [`FLAG_OUTLIER`](crate::image::FLAG_OUTLIER) = 4: a
//!   frame that disagreed with the others was left out), PIZ-compressed, written atomically. Text attributes
//!   [`ATTR_UNITS`], [`ATTR_EXPOSURES`] (comma-separated effective exposures in
//!   seconds), [`ATTR_CAMERA`] and [`ATTR_COLOUR`] record the metadata.
//!
//! **Half floats overflow at 65504** and a sun exceeds that (DESIGN.md, "Suns
//! clip"). [`Precision::Half`] therefore divides every radiance by a power of
//! two chosen so that the peak fits (variance by its square), records it in
//! the float attribute [`ATTR_SCALE`], warns, and [`read_radiance_exr`]
//! multiplies it back. A reader that ignores the attribute sees radiance /
//! scale. [`Precision::F32`] always writes scale 1.
//!
//! **Compression.** Reading supports what the `exr` crate decodes. Since
//! version 1.74.1 that includes DWAA and DWAB (a port of OpenEXRCore's DWA
//! decoder; tested against files written by OpenEXR 3.5). A file that still
//! cannot be decoded gets an error that names its compression and the fix
//! (re-save as ZIP or PIZ, e.g. `oiiotool in.exr --compression zip -o out.exr`).

use std::path::Path;

use exr::prelude::{
    f16, read, read_first_rgba_layer_from_file, AnyChannel, AnyChannels, AttributeValue, Blocks, Compression, Encoding,
    FlatSamples, Image, Layer, LayerAttributes, LineOrder, MetaData, ReadChannels, ReadLayers, SpecificChannels, Text,
    WritableImage,
};

pub use super::exr_compression::ExrCompression;
use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::image::{RadianceMap, RadianceMeta};

/// Text attribute: the radiance unit ([`RadianceMeta::units`]).
pub const ATTR_UNITS: &str = "lightprobe.units";
/// Text attribute: effective exposures in seconds, comma-separated.
pub const ATTR_EXPOSURES: &str = "lightprobe.exposures";
/// Text attribute: the camera id.
pub const ATTR_CAMERA: &str = "lightprobe.camera";
/// Text attribute: the colour space of `R`, `G`, `B` (always the camera's RGB).
pub const ATTR_COLOUR: &str = "lightprobe.colour";
/// Float attribute: stored values are radiance / scale (variance / scale²).
pub const ATTR_SCALE: &str = "lightprobe.scale";

/// Largest finite half float.
const HALF_MAX: f64 = 65504.0;
/// Smallest positive normal half float; below it half loses precision.
const HALF_MIN_NORMAL: f64 = 6.103_515_6e-5;

/// Sample type of the written channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// 32-bit float: exact.
    F32,
    /// 16-bit half float: half the size, ~0.05 % relative precision, values
    /// scaled by a power of two so that the peak fits under 65504.
    Half,
}

/// Reads the first RGB(A) layer of an EXR as a lat-long map (alpha ignored).
/// Non-finite or negative texels are reported as errors: a radiance map with
/// them is corrupt.
pub fn read_latlong(path: &Path) -> Result<LatLongMap, Error> {
    let compression = compression_of(path)?;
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
    Ok(LatLongMap::new(size.width() as u32, size.height() as u32, data))
}

/// Writes `map` as an EXR with the HDR channel layout and attributes (see the
/// module docs), PIZ-compressed, atomically. Refuses a map whose vectors do
/// not match its size, or with NaN, infinite or negative radiance or variance.
pub fn write_radiance_exr(path: &Path, map: &RadianceMap, precision: Precision) -> Result<(), Error> {
    write_radiance_exr_with(path, map, precision, ExrCompression::Piz)
}

/// [`write_radiance_exr`] with another lossless compression.
pub fn write_radiance_exr_with(
    path: &Path,
    map: &RadianceMap,
    precision: Precision,
    compression: ExrCompression,
) -> Result<(), Error> {
    write_exr(path, map, precision, compression, true)
}

/// The writer; `own_piz`: PIZ through [`piz`] (false: the `exr` crate's
/// encoder, which the tests compare it with).
fn write_exr(
    path: &Path,
    map: &RadianceMap,
    precision: Precision,
    compression: ExrCompression,
    own_piz: bool,
) -> Result<(), Error> {
    checked_len(path, map)?;
    if let Some((i, what)) = map.audit() {
        return Err(Error::bad_input(
            path,
            format!(
                "refusing to write: pixel ({}, {}) has {what}; radiance and variance must be finite and non-negative",
                i % map.width as usize,
                i / map.width as usize
            ),
        ));
    }
    let scale = match precision {
        Precision::F32 => 1.0,
        Precision::Half => half_scale(path, map),
    };
    let mut attributes = LayerAttributes::default();
    let exposures: Vec<String> = map.meta.exposures_s.iter().map(|e| e.to_string()).collect();
    for (name, value) in [
        (ATTR_UNITS, map.meta.units.as_str()),
        (ATTR_EXPOSURES, exposures.join(",").as_str()),
        (ATTR_CAMERA, map.meta.camera_id.as_str()),
        (ATTR_COLOUR, "camera RGB"),
    ] {
        // UTF-8 bytes: OpenEXR text attributes are byte strings.
        attributes.other.insert(
            Text::from(name),
            AttributeValue::Text(Text::from_slice_unchecked(value.as_bytes())),
        );
    }
    attributes
        .other
        .insert(Text::from(ATTR_SCALE), AttributeValue::F32(scale as f32));

    let encoding = Encoding {
        // PIZ by default: on radiance maps here it is both smaller (22 vs
        // 28 MB at 1280×960) and faster to write than ZIP.
        compression: compression.to_exr(),
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    // Streamed: the writer pulls each pixel through a closure, block by
    // block, straight into the temp file — no copy of the planes and no
    // in-memory file, so a 24-megapixel map costs nothing extra to write.
    // Channels are listed in the file's (ASCII) order.
    let size = (map.width as usize, map.height as usize);
    let w = size.0;
    let px = move |pos: exr::math::Vec2<usize>| pos.y() * w + pos.x();
    let (s1, s2) = (scale as f32, (scale * scale) as f32);
    macro_rules! channels {
        () => {
            SpecificChannels::build()
                .with_channel("B")
                .with_channel("G")
                .with_channel("R")
                .with_channel("flags")
                .with_channel("valid")
                .with_channel("variance.B")
                .with_channel("variance.G")
                .with_channel("variance.R")
        };
    }
    let encode = |e: exr::error::Error| std::io::Error::other(format!("cannot encode OpenEXR: {e}"));
    match precision {
        Precision::F32 => {
            let channels = channels!().with_pixel_fn(|pos| {
                let i = px(pos);
                let (c, v) = (map.pixels[i], map.variance[i]);
                (
                    c[2],
                    c[1],
                    c[0],
                    map.flags[i] as f32,
                    map.valid[i] as f32,
                    v[2],
                    v[1],
                    v[0],
                )
            });
            let image = Image::from_layer(Layer::new(size, attributes, encoding, channels));
            if own_piz && compression == ExrCompression::Piz {
                let headers = image.write().infer_meta_data();
                let planes = planes(map, 1.0, 1.0);
                return crate::io::atomic::write_atomic_with(path, |out| {
                    piz::write(out, headers, &planes).map_err(encode)
                });
            }
            crate::io::atomic::write_atomic_with(path, |out| image.write().to_buffered(out).map_err(encode))
        }
        Precision::Half => {
            let h = |v: f32| f16::from_f32(v);
            let channels = channels!().with_pixel_fn(|pos| {
                let i = px(pos);
                let (c, v) = (map.pixels[i], map.variance[i]);
                (
                    h(c[2] / s1),
                    h(c[1] / s1),
                    h(c[0] / s1),
                    h(map.flags[i] as f32),
                    h(map.valid[i] as f32),
                    h(v[2] / s2),
                    h(v[1] / s2),
                    h(v[0] / s2),
                )
            });
            let image = Image::from_layer(Layer::new(size, attributes, encoding, channels));
            if own_piz && compression == ExrCompression::Piz {
                let headers = image.write().infer_meta_data();
                let planes = planes(map, s1, s2);
                return crate::io::atomic::write_atomic_with(path, |out| {
                    piz::write(out, headers, &planes).map_err(encode)
                });
            }
            crate::io::atomic::write_atomic_with(path, |out| image.write().to_buffered(out).map_err(encode))
        }
    }
}

/// The map's channels by name, radiance divided by `s1` and variance by
/// `s2`, for the PIZ writer ([`piz`]).
fn planes(map: &RadianceMap, s1: f32, s2: f32) -> Vec<piz::Plane<'_>> {
    use piz::{Plane, Source};
    let (rgb, var) = (&map.pixels, &map.variance);
    vec![
        Plane {
            name: "R",
            source: Source::Triple(rgb, 0, s1),
        },
        Plane {
            name: "G",
            source: Source::Triple(rgb, 1, s1),
        },
        Plane {
            name: "B",
            source: Source::Triple(rgb, 2, s1),
        },
        Plane {
            name: "variance.R",
            source: Source::Triple(var, 0, s2),
        },
        Plane {
            name: "variance.G",
            source: Source::Triple(var, 1, s2),
        },
        Plane {
            name: "variance.B",
            source: Source::Triple(var, 2, s2),
        },
        Plane {
            name: "flags",
            source: Source::Count(&map.flags),
        },
        Plane {
            name: "valid",
            source: Source::Count(&map.valid),
        },
    ]
}

/// Reads an EXR written by [`write_radiance_exr`] (either precision; the
/// [`ATTR_SCALE`] is applied), or a plain RGB(A) EXR, whose variance, valid
/// count and flags read as 0 and whose metadata is empty. Uses the first layer
/// that has `R`, `G` and `B`. Errors name the file and what is wrong: no
/// `R`/`G`/`B`, subsampled channels, NaN, infinite or negative values, a bad
/// `valid`/`flags` value or attribute.
pub fn read_radiance_exr(path: &Path) -> Result<RadianceMap, Error> {
    let compression = compression_of(path)?;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .from_file(path)
        .map_err(|e| exr_error(path, compression, e))?;
    let layer = image
        .layer_data
        .iter()
        .find(|l| ["R", "G", "B"].iter().all(|n| find(l, n).is_some()))
        .ok_or_else(|| {
            let found: Vec<String> = image
                .layer_data
                .iter()
                .flat_map(|l| l.channel_data.list.iter().map(|c| c.name.to_string()))
                .collect();
            Error::bad_input(
                path,
                format!(
                    "no layer has R, G and B channels (found: {}); a radiance map needs all three",
                    found.join(", ")
                ),
            )
        })?;
    let (w, h) = (layer.size.width(), layer.size.height());
    let n = w * h;
    let (Ok(width), Ok(height)) = (u32::try_from(w), u32::try_from(h)) else {
        return Err(Error::bad_input(path, format!("image size {w}×{h} is too large")));
    };
    let attr = |name: &str| {
        layer
            .attributes
            .other
            .get(&Text::from(name))
            .or(image.attributes.other.get(&Text::from(name)))
    };
    let scale = match attr(ATTR_SCALE) {
        None => 1.0,
        Some(AttributeValue::F32(s)) => *s as f64,
        Some(AttributeValue::F64(s)) => *s,
        Some(other) => {
            return Err(Error::bad_input(
                path,
                format!("attribute {ATTR_SCALE} is {other:?}, not a float"),
            ))
        }
    };
    if !(scale.is_finite() && scale > 0.0) {
        return Err(Error::bad_input(
            path,
            format!("attribute {ATTR_SCALE} = {scale}: it must be finite and positive"),
        ));
    }
    let values = |name: &str| -> Result<Option<Vec<f32>>, Error> {
        let Some(channel) = find(layer, name) else {
            return Ok(None);
        };
        if channel.sample_data.len() != n {
            return Err(Error::bad_input(
                path,
                format!(
                    "channel {name} has {} samples for a {w}×{h} image (sampling {}×{}); subsampled channels are not supported",
                    channel.sample_data.len(),
                    channel.sampling.x(),
                    channel.sampling.y()
                ),
            ));
        }
        Ok(Some(channel.sample_data.values_as_f32().collect()))
    };
    let mut map = RadianceMap::zeros(width, height);
    for (c, name) in ["R", "G", "B"].into_iter().enumerate() {
        let rgb = values(name)?.unwrap_or_default();
        fill(path, name, &rgb, scale, &mut map.pixels, c)?;
        let var_name = format!("variance.{name}");
        match values(&var_name)? {
            Some(var) => fill(path, &var_name, &var, scale * scale, &mut map.variance, c)?,
            None if find(layer, "variance.R").is_some() || find(layer, "variance.G").is_some() => {
                return Err(Error::bad_input(
                    path,
                    format!("channel {var_name} is missing beside the other variances"),
                ));
            }
            None => {}
        }
    }
    if let Some(v) = values("valid")? {
        map.valid = small_ints(path, "valid", &v)?;
    }
    if let Some(v) = values("flags")? {
        map.flags = small_ints(path, "flags", &v)?;
    }
    let text = |name: &str| -> Result<String, Error> {
        match attr(name) {
            None => Ok(String::new()),
            Some(AttributeValue::Text(t)) => Ok(String::from_utf8_lossy(t.bytes()).into_owned()),
            Some(other) => Err(Error::bad_input(
                path,
                format!("attribute {name} is {other:?}, not text"),
            )),
        }
    };
    let exposures = text(ATTR_EXPOSURES)?;
    let exposures_s = exposures
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<f64>().map_err(|_| {
                Error::bad_input(
                    path,
                    format!("attribute {ATTR_EXPOSURES} = {exposures:?}: {s:?} is not a number"),
                )
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    map.meta = RadianceMeta {
        units: text(ATTR_UNITS)?,
        exposures_s,
        camera_id: text(ATTR_CAMERA)?,
        outliers: Vec::new(),
    };
    Ok(map)
}

/// The channel called `name`, if the layer has one.
fn find<'a>(layer: &'a Layer<AnyChannels<FlatSamples>>, name: &str) -> Option<&'a AnyChannel<FlatSamples>> {
    layer.channel_data.list.iter().find(|c| c.name.eq(name))
}

/// Multiplies stored values by `scale` into channel `c` of `out`, refusing
/// NaN, infinity (a half that overflowed) and negatives.
fn fill(path: &Path, name: &str, values: &[f32], scale: f64, out: &mut [[f32; 3]], c: usize) -> Result<(), Error> {
    for (i, (v, o)) in values.iter().zip(out.iter_mut()).enumerate() {
        let x = (*v as f64 * scale) as f32;
        if !x.is_finite() || x < 0.0 {
            return Err(Error::bad_input(
                path,
                format!(
                    "channel {name} at sample {i} is {v} (× scale {scale}): values must be finite and non-negative"
                ),
            ));
        }
        o[c] = x;
    }
    Ok(())
}

/// `valid`/`flags` samples as bytes: integers in 0..=255.
fn small_ints(path: &Path, name: &str, values: &[f32]) -> Result<Vec<u8>, Error> {
    values
        .iter()
        .enumerate()
        .map(|(i, v)| {
            if v.fract() == 0.0 && (0.0..=255.0).contains(v) {
                Ok(*v as u8)
            } else {
                Err(Error::bad_input(
                    path,
                    format!("channel {name} at sample {i} is {v}: expected an integer 0..=255"),
                ))
            }
        })
        .collect()
}

/// The pixel count, after checking that every vector matches the size.
fn checked_len(path: &Path, map: &RadianceMap) -> Result<usize, Error> {
    let n = map.width as usize * map.height as usize;
    let lens = [map.pixels.len(), map.variance.len(), map.valid.len(), map.flags.len()];
    if n == 0 || lens.iter().any(|&l| l != n) {
        return Err(Error::bad_input(
            path,
            format!(
                "refusing to write a {}×{} map with {} rgb, {} variance, {} valid and {} flags values (need {n} of each, n > 0)",
                map.width, map.height, lens[0], lens[1], lens[2], lens[3]
            ),
        ));
    }
    Ok(n)
}

/// The smallest power of two ≥ 1 such that radiance / scale and variance /
/// scale² fit in a half float; warns when it is not 1, and when values
/// fall below half's normal range.
fn half_scale(path: &Path, map: &RadianceMap) -> f64 {
    let peak = map.pixels.iter().flatten().fold(0f64, |m, &v| m.max(v as f64));
    let peak_var = map.variance.iter().flatten().fold(0f64, |m, &v| m.max(v as f64));
    let mut scale = 1f64;
    while peak / scale > HALF_MAX || peak_var / (scale * scale) > HALF_MAX {
        scale *= 2.0;
    }
    if scale > 1.0 {
        tracing::warn!(
            "{}: radiance peak {peak:.4e} (variance peak {peak_var:.4e}) exceeds half float's 65504; \
             storing values divided by {scale} (variance by {scale}²) and recording {ATTR_SCALE} = {scale} \
             — a reader that ignores {ATTR_SCALE} sees radiance / {scale}; write f32 to avoid this",
            path.display()
        );
    }
    let tiny = map
        .pixels
        .iter()
        .flatten()
        .filter(|&&v| v > 0.0 && (v as f64 / scale) < HALF_MIN_NORMAL)
        .count();
    if tiny > 0 {
        tracing::warn!(
            "{}: {tiny} radiance values fall below half float's normal range after scaling by 1/{scale} \
             and lose precision (or become 0); write f32 to keep them",
            path.display()
        );
    }
    scale
}

/// The first header's compression, for error messages.
fn compression_of(path: &Path) -> Result<Option<Compression>, Error> {
    let meta = MetaData::read_from_file(path, false).map_err(|e| exr_error(path, None, e))?;
    Ok(meta.headers.first().map(|h| h.compression))
}

fn exr_error(path: &Path, compression: Option<Compression>, e: exr::error::Error) -> Error {
    match (compression, &e) {
        (_, exr::error::Error::Io(io)) if io.kind() == std::io::ErrorKind::NotFound => {
            Error::bad_input(path, "no such file")
        }
        (Some(c @ (Compression::DWAA(_) | Compression::DWAB(_))), _) => Error::bad_input(
            path,
            format!(
                "EXR uses {c} compression, which could not be decoded ({e}); re-save it with ZIP or PIZ compression"
            ),
        ),
        _ => Error::bad_input(path, format!("not a readable OpenEXR file: {e}")),
    }
}

mod huffman;
mod piz;
#[cfg(test)]
mod piz_tests;
#[cfg(test)]
mod tests;
