//! Sample selection: deterministic, stratified, edge-avoiding, and the same
//! whether the frames are held at once or streamed.

use super::*;

/// A `w`×`h` 8-bit frame with code `f(x, y)` in all three channels.
fn frame(w: u32, h: u32, f: impl Fn(u32, u32) -> u16) -> RgbImage {
    let pixels = (0..h)
        .flat_map(|y| (0..w).flat_map(move |x| [x, y]))
        .collect::<Vec<_>>();
    RgbImage {
        width: w,
        height: h,
        bit_depth: 8,
        pixels: pixels.chunks_exact(2).flat_map(|p| [f(p[0], p[1]); 3]).collect(),
    }
}

/// A frame of the radiance field `l(x, y)` at exposure `t` through a gamma-2.2 camera.
fn exposed(w: u32, h: u32, t: f64, l: impl Fn(u32, u32) -> f64) -> RgbImage {
    frame(w, h, |x, y| {
        ((l(x, y) * t).clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0).round() as u16
    })
}

/// A scrambled radiance field over four decades (no structure a grid could alias with).
fn scrambled(x: u32, y: u32) -> f64 {
    let hsh = (x.wrapping_mul(73_856_093) ^ y.wrapping_mul(19_349_663)) % 10_007;
    10f64.powf(-2.0 + 4.0 * hsh as f64 / 10_007.0)
}

/// Everything a selection decided: each sample's pixel and bins.
fn dump(s: &Samples) -> Vec<((u32, u32), Vec<usize>)> {
    (0..s.len())
        .map(|i| {
            let bins = (0..s.frames())
                .flat_map(|j| (0..3).map(move |c| (j, c)))
                .map(|(j, c)| s.bin(i, j, c));
            (s.pixel(i), bins.collect())
        })
        .collect()
}

#[test]
fn selection_is_deterministic_and_streaming_draws_the_same_samples() {
    // 1300×950 is over 4 × 300 000 pixels: the candidate grid has step 2.
    let (w, h) = (1300, 950);
    let times = [0.01, 0.1, 1.0, 10.0, 100.0];
    let images: Vec<RgbImage> = times.iter().map(|&t| exposed(w, h, t, scrambled)).collect();
    let a = Samples::select(&images, &times, 2000);
    assert!(a.len() >= 1500, "{} samples", a.len());
    assert!((0..a.len()).all(|i| a.pixel(i).0.is_multiple_of(2) && a.pixel(i).1.is_multiple_of(2)));
    assert_eq!(dump(&a), dump(&Samples::select(&images, &times, 2000)));
    let mut source = SampleSource::new(&times);
    for im in images.iter().take(4) {
        source.push(im.clone());
    }
    assert!(source.select(2000).is_none(), "a frame short");
    source.push(images[4].clone());
    let b = source.select(2000).unwrap();
    assert_eq!(dump(&a), dump(&b));
    assert_eq!((a.log_t.clone(), a.repeats.clone()), (b.log_t, b.repeats));
}

#[test]
fn every_code_band_of_every_frame_is_sampled_however_rare() {
    // 99% of the pixels are one flat patch; the rest, a strip, spans four decades.
    let (w, h) = (400, 300);
    let strip = |x: u32, y: u32| {
        if y < 3 {
            10f64.powf(-2.0 + 4.0 * (y * w + x) as f64 / (3 * w) as f64)
        } else {
            0.05
        }
    };
    let times = [0.02, 0.2, 2.0, 20.0];
    let images: Vec<RgbImage> = times.iter().map(|&t| exposed(w, h, t, strip)).collect();
    let s = Samples::select(&images, &times, 1000);
    for (j, im) in images.iter().enumerate() {
        let present: std::collections::BTreeSet<usize> =
            im.pixels.chunks_exact(3).map(|p| (p[1] as usize * BINS) >> 8).collect();
        let sampled: std::collections::BTreeSet<usize> = (0..s.len()).map(|i| (s.bin(i, j, 1) * BINS) >> 8).collect();
        assert_eq!(present, sampled, "frame {j}: code bands present vs sampled");
    }
    let flat = (0..s.len()).filter(|&i| s.pixel(i).1 >= 3).count();
    assert!(
        flat * 5 < s.len(),
        "the flat patch is 99% of the pixels but must not dominate: {flat} of {}",
        s.len()
    );
}

#[test]
fn pixels_on_an_edge_or_the_border_are_skipped_while_others_remain() {
    // A smooth diagonal triangle wave, flat-topped so that every code band
    // has many pixels off the border and off the step (a band whose only
    // pixels are edges keeps them: a rare code matters more), with a step of
    // a third of full scale at x = 100.
    let (w, h) = (200, 150);
    let scene = |x: u32, y: u32| {
        let v = (x + y) % 240;
        0.02 + 0.5 * v.min(240 - v).clamp(10, 110) as f64 / 120.0 + if x >= 100 { 0.4 } else { 0.0 }
    };
    let times = [0.25, 0.5, 1.0, 2.0];
    let images: Vec<RgbImage> = times.iter().map(|&t| exposed(w, h, t, scene)).collect();
    let s = Samples::select(&images, &times, 1000);
    assert!(s.len() > 200);
    let xs: Vec<u32> = (0..s.len()).map(|i| s.pixel(i).0).collect();
    let ys: Vec<u32> = (0..s.len()).map(|i| s.pixel(i).1).collect();
    assert!(xs.iter().all(|&x| x != 99 && x != 100), "a sample on the step");
    assert!(xs.iter().all(|&x| x != 0 && x != w - 1) && ys.iter().all(|&y| y != 0 && y != h - 1));
    assert!(
        xs.iter().any(|&x| x < 99) && xs.iter().any(|&x| x > 100),
        "both sides sampled"
    );
}

#[test]
fn repeated_exposures_are_one_averaged_observation() {
    let (w, h) = (64, 48);
    let codes = |x: u32, y: u32| (20 + (x + y) % 200) as u16;
    let images = [
        frame(w, h, codes),
        frame(w, h, |x, y| codes(x, y) + 1),
        frame(w, h, |x, y| (codes(x, y) + 40).min(255)),
    ];
    let s = Samples::select(&images, &[0.5, 0.5, 1.0], 200);
    assert_eq!((s.frames(), s.repeats.clone()), (2, vec![2, 1]));
    assert!((s.log_t[0] - 0.5f64.ln()).abs() < 1e-12 && s.log_t[1].abs() < 1e-12);
    for i in 0..s.len() {
        let (x, y) = s.pixel(i);
        assert_eq!(s.position(i, 0, 0), codes(x, y) as f64 + 0.5, "the mean of z and z + 1");
    }
}
