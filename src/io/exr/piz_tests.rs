//! The PIZ writer ([`super::piz`], [`super::huffman`]) against the `exr`
//! crate's own PIZ encoder, on maps that take each path (14- and 16-bit
//! wavelet, zero runs and symbol runs in the Huffman code, raw blocks, a
//! short last block, half floats): the crate decodes what it writes to the
//! same map, exactly, and the chunks are as small. (Huffman trees differ
//! only where frequencies tie, so chunks can differ by a few bits.)

use std::fs::File;
use std::io::BufReader;

use super::*;
use crate::rng::Rng;

/// The compressed bytes of every chunk of `path`, in file order.
fn chunks(path: &Path) -> Vec<(i32, Vec<u8>)> {
    let reader = exr::block::read(BufReader::new(File::open(path).unwrap()), true).unwrap();
    reader
        .all_chunks(true)
        .unwrap()
        .map(|c| match c.unwrap().compressed_block {
            exr::block::chunk::CompressedBlock::ScanLine(b) => (b.y_coordinate, b.compressed_pixels_le),
            other => panic!("not a scan-line chunk: {other:?}"),
        })
        .collect()
}

/// A map of `w` × `h` whose radiance spans `decades` around 1, with
/// variances, counts and flags set: `decades` ≥ 30 makes the low words of
/// the floats nearly all distinct (the 16-bit wavelet).
fn random_map(w: u32, h: u32, decades: f64, seed: u64) -> RadianceMap {
    let mut rng = Rng::new(seed);
    let mut m = RadianceMap::zeros(w, h);
    let mut v = || 10f64.powf(decades * (rng.uniform() - 0.5)) as f32;
    for i in 0..(w * h) as usize {
        m.pixels[i] = [v(), v(), v()];
        m.variance[i] = [v() * 1e-3, v() * 1e-3, v() * 1e-3];
        m.valid[i] = (i % 7) as u8;
        m.flags[i] = (i % 5 == 0) as u8;
    }
    m.meta.units = "test".into();
    m
}

/// Writes `m` with both encoders and checks that the crate reads ours as
/// it reads its own (exactly `m` at f32), and that our chunks are no
/// bigger than its, to 0.1% in all.
fn same_as_exr_crate(m: &RadianceMap, precision: Precision, what: &str) {
    let dir = tempfile::tempdir().unwrap();
    let (ours, theirs) = (dir.path().join("ours.exr"), dir.path().join("theirs.exr"));
    write_exr(&ours, m, precision, ExrCompression::Piz, true).unwrap();
    write_exr(&theirs, m, precision, ExrCompression::Piz, false).unwrap();
    let (a, b) = (chunks(&ours), chunks(&theirs));
    assert_eq!(a.len(), b.len(), "{what}: chunk count");
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x.0, y.0, "{what}: chunk {k} y");
    }
    let size = |c: &[(i32, Vec<u8>)]| c.iter().map(|x| x.1.len()).sum::<usize>() as f64;
    assert!(
        size(&a) <= size(&b) * 1.001 + 8.0,
        "{what}: {} bytes of chunks against the crate's {}",
        size(&a),
        size(&b)
    );
    assert_eq!(
        read_radiance_exr(&ours).unwrap(),
        read_radiance_exr(&theirs).unwrap(),
        "{what}"
    );
    if precision == Precision::F32 {
        assert_eq!(&read_radiance_exr(&ours).unwrap(), m, "{what}: round trip");
    }
}

#[test]
fn piz_chunks_decode_like_the_exr_crates_and_are_as_small() {
    for (w, h, decades, what) in [
        (64, 64, 7.0, "seven decades, 2 blocks"),
        (257, 70, 7.0, "odd width, a short last block"),
        (37, 45, 40.0, "40 decades: 16-bit wavelet"),
        (300, 33, 0.5, "half a decade"),
    ] {
        let m = random_map(w, h, decades, u64::from(w * h));
        same_as_exr_crate(&m, Precision::F32, what);
        same_as_exr_crate(&m, Precision::Half, what);
    }
}

#[test]
fn piz_handles_constant_tiny_and_incompressible_blocks() {
    // All zero: no value in the bitmap (min > max) and one long symbol run.
    same_as_exr_crate(&RadianceMap::zeros(128, 40), Precision::F32, "zeros");
    // A constant non-zero map: runs of 256 coded with the pseudo-symbol.
    let mut m = RadianceMap::zeros(200, 32);
    m.pixels.iter_mut().for_each(|p| *p = [1.5, 2.5, 3.5]);
    m.valid.iter_mut().for_each(|v| *v = 6);
    same_as_exr_crate(&m, Precision::F32, "constant");
    // One pixel of random bits: PIZ's overhead exceeds the raw 32 bytes.
    same_as_exr_crate(&random_map(1, 1, 40.0, 3), Precision::F32, "one pixel");
    same_as_exr_crate(&random_map(3, 2, 40.0, 4), Precision::Half, "3×2 half");
}

#[test]
fn piz_output_is_smaller_than_raw_on_a_radiance_map() {
    let dir = tempfile::tempdir().unwrap();
    let m = random_map(256, 128, 7.0, 9);
    let (piz, none) = (dir.path().join("piz.exr"), dir.path().join("none.exr"));
    write_radiance_exr_with(&piz, &m, Precision::F32, ExrCompression::Piz).unwrap();
    write_radiance_exr_with(&none, &m, Precision::F32, ExrCompression::None).unwrap();
    let (a, b) = (
        std::fs::metadata(&piz).unwrap().len(),
        std::fs::metadata(&none).unwrap().len(),
    );
    // Random mantissas over seven decades leave little to gain: a few %.
    assert!(a < b, "PIZ {a} bytes against {b} raw");
}
