//! Tests for `io::exr`: the HDR channel layout, half-float scaling, plain and
//! DWA-compressed inputs, and clear errors.

use super::*;
use crate::image::{FLAG_CLIPPED, FLAG_DARK};

/// A real map from the repository's `tests/data/valid/envmaps/`.
fn real_map(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/valid/envmaps")
        .join(name)
}

/// A small map with every field set and values spanning many stops.
fn sample_map(w: u32, h: u32) -> RadianceMap {
    let mut m = RadianceMap::zeros(w, h);
    for i in 0..(w * h) as usize {
        let t = i as f32;
        m.pixels[i] = [0.01 + t * 1.25, 0.5 + (t * 0.37).sin().abs() * 3.0, 1e-3 * (1.0 + t)];
        m.variance[i] = [1e-4 * (1.0 + t), 0.0, 2.5e-7 * t];
        m.valid[i] = (i % 7) as u8;
        m.flags[i] = [0, FLAG_CLIPPED, FLAG_DARK, FLAG_CLIPPED | FLAG_DARK][i % 4];
    }
    m.meta = RadianceMeta {
        units: "camera DN per second at gain 1 (µ-test)".into(),
        exposures_s: vec![1.0 / 200.0, 0.01, 1.0 / 30.0, 0.5, 1.0, 2.0, 1e-5],
        camera_id: "sim-0".into(),
        outliers: Vec::new(),
    };
    m
}

fn scale_attribute(path: &Path) -> Option<f32> {
    let meta = MetaData::read_from_file(path, false).unwrap();
    match meta.headers[0].own_attributes.other.get(&Text::from(ATTR_SCALE)) {
        Some(AttributeValue::F32(s)) => Some(*s),
        _ => None,
    }
}

/// Writes a plain EXR with the given f32 channels.
fn write_plain(path: &Path, w: usize, h: usize, channels: Vec<(&str, Vec<f32>)>, compression: Compression) {
    let list: Vec<_> = channels
        .into_iter()
        .map(|(name, v)| AnyChannel::new(name, FlatSamples::F32(v)))
        .collect();
    let encoding = Encoding {
        compression,
        ..Encoding::default()
    };
    let layer = Layer::new(
        (w, h),
        LayerAttributes::default(),
        encoding,
        AnyChannels::sort(list.into()),
    );
    Image::from_layer(layer).write().to_file(path).unwrap();
}

#[test]
fn f32_round_trip_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("radiance.exr");
    let m = sample_map(7, 5);
    write_radiance_exr(&p, &m, Precision::F32).unwrap();
    let back = read_radiance_exr(&p).unwrap();
    assert_eq!(back, m);
    assert_eq!(scale_attribute(&p), Some(1.0));
    let meta = MetaData::read_from_file(&p, false).unwrap();
    assert!(matches!(meta.headers[0].compression, Compression::PIZ));
    let names: Vec<String> = meta.headers[0]
        .channels
        .list
        .iter()
        .map(|c| c.name.to_string())
        .collect();
    for n in [
        "R",
        "G",
        "B",
        "variance.R",
        "variance.G",
        "variance.B",
        "valid",
        "flags",
    ] {
        assert!(names.iter().any(|x| x == n), "{n} missing from {names:?}");
    }
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "temp file left behind"
    );
}

#[test]
fn half_scales_a_sun_instead_of_overflowing() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("sun.exr");
    let mut m = sample_map(16, 8);
    let sun = 5e7f32;
    m.pixels[37] = [sun, 0.9 * sun, 0.8 * sun];
    m.variance[37] = [(0.01 * sun).powi(2), 0.0, 1.0];
    m.flags[37] = FLAG_CLIPPED;
    write_radiance_exr(&p, &m, Precision::Half).unwrap();

    let scale = scale_attribute(&p).unwrap();
    assert!(
        scale > 1.0 && scale.log2().fract() == 0.0,
        "scale {scale} must be a power of two > 1"
    );
    // Raw stored values fit in half (no inf in the file).
    let raw = exr::prelude::read_first_flat_layer_from_file(&p).unwrap();
    for c in &raw.layer_data.channel_data.list {
        assert!(matches!(c.sample_data, FlatSamples::F16(_)), "{} is not half", c.name);
        assert!(
            c.sample_data.values_as_f32().all(f32::is_finite),
            "{} overflowed",
            c.name
        );
    }

    let back = read_radiance_exr(&p).unwrap();
    let rel = |a: f32, b: f32| ((a - b) / b).abs();
    for c in 0..3 {
        assert!(
            rel(back.pixels[37][c], m.pixels[37][c]) < 1e-3,
            "sun channel {c}: {:?}",
            back.pixels[37]
        );
    }
    assert!(
        rel(back.variance[37][0], m.variance[37][0]) < 2e-3,
        "{:?}",
        back.variance[37]
    );
    // Ordinary values that stay in half's normal range keep half precision.
    for i in 0..m.pixels.len() {
        for c in 0..3 {
            let (a, b) = (back.pixels[i][c], m.pixels[i][c]);
            if (b / scale) as f64 >= HALF_MIN_NORMAL {
                assert!(rel(a, b) < 1e-3, "pixel {i} channel {c}: {a} vs {b}");
            }
        }
    }
    assert_eq!(back.valid, m.valid);
    assert_eq!(back.flags, m.flags);
    assert_eq!(back.meta, m.meta);
}

#[test]
fn half_peak_that_fits_gets_scale_one() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("fits.exr");
    let mut m = sample_map(4, 4);
    m.pixels[3] = [65504.0, 60000.0, 1.0];
    write_radiance_exr(&p, &m, Precision::Half).unwrap();
    assert_eq!(scale_attribute(&p), Some(1.0));
    let back = read_radiance_exr(&p).unwrap();
    assert_eq!(back.pixels[3][0], 65504.0);
}

#[test]
fn reads_a_plain_rgb_exr_with_zero_extras() {
    let p = real_map("courtyard.exr");
    let m = read_radiance_exr(&p).unwrap();
    assert_eq!((m.width, m.height), (1024, 512));
    assert_eq!(m.pixels.len(), 1024 * 512);
    let peak = m.pixels.iter().flatten().fold(0f32, |a, &b| a.max(b));
    assert!((40.0..70.0).contains(&peak), "courtyard peaks near 55, got {peak}");
    assert!(m.variance.iter().all(|v| *v == [0.0; 3]));
    assert!(m.valid.iter().all(|&v| v == 0) && m.flags.iter().all(|&f| f == 0));
    assert_eq!(m.meta, RadianceMeta::default());
    // Same pixels as the lat-long reader.
    let ll = read_latlong(&p).unwrap();
    assert_eq!(ll.pixels, m.pixels);
}

#[test]
fn missing_rgb_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("lum.exr");
    write_plain(&p, 4, 2, vec![("Y", vec![1.0; 8])], Compression::ZIP16);
    let e = read_radiance_exr(&p).unwrap_err().to_string();
    assert!(
        e.contains("lum.exr") && e.contains("R, G and B") && e.contains("found: Y"),
        "{e}"
    );
}

#[test]
fn non_finite_and_negative_values_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    for (bad, what) in [(f32::NAN, "NaN"), (f32::INFINITY, "inf"), (-1.0, "-1")] {
        let p = dir.path().join("bad.exr");
        let mut g = vec![1.0; 8];
        g[5] = bad;
        write_plain(
            &p,
            4,
            2,
            vec![("R", vec![1.0; 8]), ("G", g), ("B", vec![1.0; 8])],
            Compression::ZIP16,
        );
        let e = read_radiance_exr(&p).unwrap_err().to_string();
        assert!(
            e.contains("channel G at sample 5") && e.contains(what) && e.contains("finite"),
            "{e}"
        );
    }
}

#[test]
fn bad_valid_channel_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("valid.exr");
    let mut valid = vec![2.0; 8];
    valid[1] = 2.5;
    let one = || vec![1.0; 8];
    write_plain(
        &p,
        4,
        2,
        vec![("R", one()), ("G", one()), ("B", one()), ("valid", valid)],
        Compression::ZIP16,
    );
    let e = read_radiance_exr(&p).unwrap_err().to_string();
    assert!(e.contains("channel valid at sample 1 is 2.5"), "{e}");
}

#[test]
fn write_refuses_bad_maps() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("out.exr");
    let mut m = sample_map(3, 2);
    m.pixels[4][1] = f32::NAN;
    let e = write_radiance_exr(&p, &m, Precision::F32).unwrap_err().to_string();
    assert!(e.contains("pixel (1, 1)") && e.contains("NaN"), "{e}");
    let mut m = sample_map(3, 2);
    m.valid.pop();
    let e = write_radiance_exr(&p, &m, Precision::Half).unwrap_err().to_string();
    assert!(e.contains("5 valid") && e.contains("need 6"), "{e}");
    assert!(!p.exists());
}

#[test]
fn garbage_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.exr");
    std::fs::write(&p, b"not an exr at all").unwrap();
    for e in [read_latlong(&p).unwrap_err(), read_radiance_exr(&p).unwrap_err()] {
        let e = e.to_string();
        assert!(e.contains("x.exr") && e.contains("OpenEXR"), "{e}");
    }
    let e = read_radiance_exr(&dir.path().join("none.exr")).unwrap_err().to_string();
    assert!(e.contains("none.exr") && e.contains("no such file"), "{e}");
}

#[test]
fn reads_a_real_envmap() {
    let m = read_latlong(&real_map("courtyard.exr")).unwrap();
    assert_eq!((m.width, m.height), (1024, 512));
    let peak = m.peak();
    assert!((40.0..70.0).contains(&peak), "courtyard peaks near 55, got {peak}");
}

/// Test fixtures (see `tests/data/exr/README.md` for their provenance).
const DWAA_HALF_16X16: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/valid/exr/dwaa_half_16x16.exr"
));
const DWAB_FLOAT_16X16: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/valid/exr/dwab_float_16x16.exr"
));

/// DWAA (half) and DWAB (float) files written by OpenEXR 3.5.3 (Python
/// `OpenEXR`): R = (0.5 + x/4)(1 + sin(y/3)/4) with R(7, 5) = 1000,
/// G = 0.5 + y/8 + 0.05x, B = exp((x + y)/12)/4, 16×16. The expected sums and
/// pixels are what OpenEXR itself decodes (DWA is lossy: ~2 % off the formula).
#[test]
fn reads_dwa_files_written_by_openexr() {
    let dir = tempfile::tempdir().unwrap();
    for (hex, name, compression) in [
        (DWAA_HALF_16X16, "dwaa.exr", "DWAA"),
        (DWAB_FLOAT_16X16, "dwab.exr", "DWAB"),
    ] {
        let p = dir.path().join(name);
        std::fs::write(&p, hex).unwrap();
        let c = MetaData::read_from_file(&p, false).unwrap().headers[0].compression;
        assert!(format!("{c:?}").starts_with(compression), "{c:?}");
        let m = read_radiance_exr(&p).unwrap();
        assert_eq!((m.width, m.height), (16, 16));
        let px = |x: usize, y: usize| m.pixels[y * 16 + x];
        let close = |a: [f32; 3], b: [f32; 3]| a.iter().zip(b).all(|(a, b)| (a - b).abs() <= 1e-3 * b.abs());
        assert!(
            close(px(7, 5), [993.0, 1.4716797, 0.67089844]),
            "{name}: {:?}",
            px(7, 5)
        );
        assert!(
            close(px(15, 15), [3.2382813, 3.1230469, 3.0488281]),
            "{name}: {:?}",
            px(15, 15)
        );
        assert!(
            close(px(9, 3), [3.3300781, 1.3251953, 0.6791992]),
            "{name}: {:?}",
            px(9, 3)
        );
        let mut sum = [0f64; 3];
        for p in &m.pixels {
            for c in 0..3 {
                sum[c] += p[c] as f64;
            }
        }
        for (s, want) in sum.iter().zip([1614.3337, 464.38379, 258.51611]) {
            assert!((s - want).abs() < 1e-3 * want, "{name}: sums {sum:?}");
        }
        let ll = read_latlong(&p).unwrap();
        assert_eq!(ll.pixels, m.pixels);
    }
}

/// A DWA file that does not decode names its compression and the fix.
#[test]
fn broken_dwa_names_compression_and_fix() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("broken.exr");
    let mut bytes = DWAA_HALF_16X16.to_vec();
    let n = bytes.len();
    // Keep the header and offset table; wreck the DWA chunk's counters.
    for b in &mut bytes[n - 400..n - 300] {
        *b = 0xff;
    }
    std::fs::write(&p, &bytes).unwrap();
    for e in [read_radiance_exr(&p).unwrap_err(), read_latlong(&p).unwrap_err()] {
        let e = e.to_string();
        assert!(e.contains("DWAA") && e.contains("ZIP or PIZ"), "{e}");
    }
}

#[test]
fn every_offered_compression_round_trips_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let m = sample_map(40, 33);
    for (name, want) in [
        ("piz", Compression::PIZ),
        ("ZIP", Compression::ZIP16),
        ("rle", Compression::RLE),
        ("none", Compression::Uncompressed),
    ] {
        let c: ExrCompression = name.parse().unwrap();
        let p = dir.path().join(format!("{name}.exr"));
        write_radiance_exr_with(&p, &m, Precision::F32, c).unwrap();
        assert_eq!(read_radiance_exr(&p).unwrap(), m, "{name}");
        let meta = MetaData::read_from_file(&p, false).unwrap();
        assert_eq!(meta.headers[0].compression, want, "{name}");
    }
    let e = "dwaa".parse::<ExrCompression>().unwrap_err();
    assert!(e.contains("piz, zip, rle or none"), "{e}");
}
