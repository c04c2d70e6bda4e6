//! Tests for `io::rgbe`: round trip within RGBE precision, RLE, flat and
//! old-style scanlines, orientations, and clear errors on bad input.

use super::*;

fn header(res: &str) -> Vec<u8> {
    format!("#?RADIANCE\n# hand-made\nFORMAT=32-bit_rle_rgbe\n\n{res}\n").into_bytes()
}

/// A map spanning ~17 orders of magnitude, with colours, zeros and a sun.
fn sample_map(w: u32, h: u32) -> RadianceMap {
    let mut m = RadianceMap::zeros(w, h);
    for (i, p) in m.pixels.iter_mut().enumerate() {
        let t = i as f32;
        let base = 10f32.powf(-6.0 + (t * 0.37) % 14.0);
        *p = [base, base * (0.2 + (t * 0.1).sin().abs()), base * 0.01 * (i % 5) as f32];
    }
    m.pixels[3] = [0.0; 3];
    m.pixels[4] = [5e7, 4.5e7, 4e7];
    m.pixels[5] = [1e30, 0.0, 1.0];
    m.meta = RadianceMeta {
        units: "camera DN per second at gain 1".into(),
        exposures_s: vec![0.005, 0.01, 1.0 / 30.0, 0.5, 1.0, 2.0],
        camera_id: "sim-0".into(),
        outliers: Vec::new(),
    };
    m
}

fn assert_close(back: &RadianceMap, m: &RadianceMap) {
    assert_eq!((back.width, back.height), (m.width, m.height));
    for (i, (a, b)) in back.pixels.iter().zip(&m.pixels).enumerate() {
        let peak = b[0].max(b[1]).max(b[2]);
        for c in 0..3 {
            // The largest channel: < 1 % relative; the others: one mantissa step of it.
            let tol = if b[c] == peak { 0.01 * peak } else { peak / 128.0 };
            assert!((a[c] - b[c]).abs() <= tol, "pixel {i} channel {c}: {a:?} vs {b:?}");
        }
    }
}

#[test]
fn round_trip_within_rgbe_precision() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("probe.hdr");
    let m = sample_map(40, 6);
    write_rgbe(&p, &m).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    assert!(text.starts_with("#?RADIANCE\n"), "{text:.40}");
    assert!(text.contains("FORMAT=32-bit_rle_rgbe\n\n-Y 6 +X 40\n"));
    let back = read_rgbe(&p).unwrap();
    assert_close(&back, &m);
    assert_eq!(back.pixels[3], [0.0; 3], "black stays black");
    assert_eq!(back.meta, m.meta);
    assert!(back.variance.iter().all(|v| *v == [0.0; 3]));
    assert!(back.valid.iter().all(|&v| v == 0) && back.flags.iter().all(|&f| f == 0));
}

#[test]
fn writes_new_style_rle() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("flat.hdr");
    let mut m = RadianceMap::zeros(256, 8);
    m.pixels.iter_mut().for_each(|p| *p = [1.0, 0.5, 0.25]);
    write_rgbe(&p, &m).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    assert!(
        bytes.len() < 256 * 8 * 4 / 10,
        "{} bytes: not run-length encoded",
        bytes.len()
    );
    let start = bytes.windows(10).position(|w| w == b"+X 256\n\x02\x02\x01").unwrap();
    assert!(start > 0);
    let back = read_rgbe(&p).unwrap();
    assert!(back.pixels.iter().all(|p| *p == back.pixels[0]));
    assert_close(&back, &m);
}

#[test]
fn rle_literals_and_runs_mix() {
    // Every run and literal length around the 4/127/128 boundaries.
    let mut data = Vec::new();
    for len in [1usize, 2, 3, 4, 5, 126, 127, 128, 129, 300] {
        data.extend(std::iter::repeat_n((len % 251) as u8, len));
        data.extend((0..len).map(|i| (i * 7 % 256) as u8));
    }
    let mut out = Vec::new();
    rle_encode(&data, &mut out);
    let w = data.len();
    let mut line = vec![[0u8; 4]; w];
    let mut file = vec![2, 2, (w >> 8) as u8, (w & 0xff) as u8];
    for _ in 0..4 {
        file.extend_from_slice(&out);
    }
    let mut r = Reader { bytes: &file, pos: 0 };
    read_scanline(&mut r, &mut line).unwrap();
    assert_eq!(r.pos, file.len());
    assert!(line.iter().zip(&data).all(|(p, d)| p == &[*d; 4]));
}

#[test]
fn reads_flat_scanlines() {
    let dir = tempfile::tempdir().unwrap();
    let m = sample_map(16, 3);
    // Flat pixels at a width where RLE would be allowed; narrow images are
    // always flat, which the writer does itself.
    let mut file = header("-Y 3 +X 16");
    for p in &m.pixels {
        file.extend_from_slice(&to_rgbe(*p).unwrap());
    }
    let p = dir.path().join("flat.hdr");
    std::fs::write(&p, &file).unwrap();
    assert_close(&read_rgbe(&p).unwrap(), &m);

    let narrow = sample_map(5, 4);
    let q = dir.path().join("narrow.hdr");
    write_rgbe(&q, &narrow).unwrap();
    let bytes = std::fs::read(&q).unwrap();
    let data_start = bytes.windows(5).position(|w| w == b"+X 5\n").unwrap() + 5;
    assert_eq!(bytes.len() - data_start, 5 * 4 * 4, "narrow scanlines are flat");
    assert_close(&read_rgbe(&q).unwrap(), &narrow);
}

#[test]
fn reads_old_style_runs_and_orientation() {
    let dir = tempfile::tempdir().unwrap();
    // +Y: the first scanline in the file is the bottom row.
    let mut file = header("+Y 2 -X 3");
    let a = to_rgbe([1.0, 1.0, 1.0]).unwrap();
    let b = to_rgbe([4.0, 2.0, 1.0]).unwrap();
    file.extend_from_slice(&a); // bottom row, right to left: a, a, a via a run of 2
    file.extend_from_slice(&[1, 1, 1, 2]);
    file.extend_from_slice(&b); // top row, right to left: b, a, a
    file.extend_from_slice(&a);
    file.extend_from_slice(&a);
    let p = dir.path().join("old.hdr");
    std::fs::write(&p, &file).unwrap();
    let m = read_rgbe(&p).unwrap();
    let (va, vb) = (from_rgbe(a, 1.0), from_rgbe(b, 1.0));
    assert_eq!(m.pixels, vec![va, va, vb, va, va, va]);
}

#[test]
fn exposure_header_is_divided_out() {
    let dir = tempfile::tempdir().unwrap();
    let mut file = b"#?RADIANCE\nEXPOSURE=2\nEXPOSURE=4\nFORMAT=32-bit_rle_rgbe\n\n-Y 1 +X 1\n".to_vec();
    file.extend_from_slice(&to_rgbe([8.0, 8.0, 8.0]).unwrap());
    let p = dir.path().join("exp.hdr");
    std::fs::write(&p, &file).unwrap();
    let v = read_rgbe(&p).unwrap().pixels[0][0];
    assert!((v - 1.0).abs() < 0.01, "{v}");
}

#[test]
fn truncated_files_are_clear_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("full.hdr");
    write_rgbe(&p, &sample_map(40, 6)).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let q = dir.path().join("cut.hdr");
    for len in 0..bytes.len() {
        std::fs::write(&q, &bytes[..len]).unwrap();
        let e = read_rgbe(&q).unwrap_err().to_string();
        assert!(
            e.contains("cut.hdr") && (e.contains("truncated") || e.contains("empty")),
            "{len}: {e}"
        );
    }
    std::fs::write(&q, &bytes[..bytes.len() - 3]).unwrap();
    let e = read_rgbe(&q).unwrap_err().to_string();
    assert!(e.contains("scanline 5 of 6") && e.contains("truncated"), "{e}");
}

#[test]
fn corrupt_data_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.hdr");
    let cases: [(&[u8], &str); 5] = [
        (b"P6\n1 1\n255\n", "not a Radiance"),
        (b"#?RADIANCE\nFORMAT=32-bit_rle_xyze\n\n-Y 1 +X 1\n\0\0\0\0", "xyze"),
        (b"#?RADIANCE\n\n+X 1 -Y 1\n\0\0\0\0", "transposed"),
        (b"#?RADIANCE\n\n-Y 1 +X 99999999999\n", "resolution"),
        (b"#?RADIANCE\n\n-Y 1 +X 8\n\x02\x02\x00\x08\x00", "zero-length"),
    ];
    for (bytes, want) in cases {
        std::fs::write(&p, bytes).unwrap();
        let e = read_rgbe(&p).unwrap_err().to_string();
        assert!(e.contains("bad.hdr") && e.contains(want), "{want}: {e}");
    }
    let e = read_rgbe(&dir.path().join("none.hdr")).unwrap_err().to_string();
    assert!(e.contains("none.hdr"), "{e}");
}

#[test]
fn write_refuses_values_rgbe_cannot_hold() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("out.hdr");
    for bad in [-1.0, f32::NAN, f32::INFINITY, 3e38] {
        let mut m = sample_map(8, 2);
        m.pixels[9] = [1.0, bad, 1.0];
        let e = write_rgbe(&p, &m).unwrap_err().to_string();
        assert!(e.contains("pixel (1, 1)") && e.contains("refusing"), "{bad}: {e}");
    }
    let mut m = sample_map(8, 2);
    m.pixels.pop();
    assert!(write_rgbe(&p, &m).is_err());
    assert!(!p.exists());
}

#[test]
fn the_exponent_is_frexps_over_the_whole_f32_range() {
    // Powers of two and their neighbours from the smallest subnormal to the
    // largest finite f32, against frexp computed by exact f64 scaling.
    let mut values = Vec::new();
    for k in -149..=127 {
        let p = 2f64.powi(k) as f32;
        values.extend([p, p.next_down(), p.next_up(), p * 1.7]);
    }
    for v in values.into_iter().filter(|v| v.is_finite() && *v > 0.0) {
        let got = to_rgbe([v, v * 0.25, 0.0]);
        let mut e = 0i32;
        let mut m = v as f64;
        while m >= 1.0 {
            m /= 2.0;
            e += 1;
        }
        while m < 0.5 {
            m *= 2.0;
            e -= 1;
        }
        let want = if e > 127 {
            None
        } else if e < -127 {
            Some([0; 4])
        } else {
            let k = 256.0 / 2f64.powi(e);
            let q = |c: f32| ((c as f64 * k) as u32).min(255) as u8;
            Some([q(v), q(v * 0.25), 0, (e + 128) as u8])
        };
        assert_eq!(got, want, "v = {v:e} (frexp exponent {e})");
    }
}
