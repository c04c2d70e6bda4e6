//! Frames that disagree: a patch that moved in one frame, and a frame with
//! its own tone curve, in a noisy synthetic bracket whose truth is known.

use std::path::{Path, PathBuf};

use lightprobe::hdr::merge::MergeOptions;
use lightprobe::hdr::pipeline::{stack_to_radiance, Radiance, RecoverOptions};
use lightprobe::hdr::stack::ExposureStack;
use lightprobe::image::FLAG_OUTLIER;
use lightprobe::rng::Rng;

const W: u32 = 240;
const H: u32 = 160;
/// The paper's stops.
const TIMES: [f64; 6] = [1.0 / 200.0, 1.0 / 100.0, 1.0 / 30.0, 0.5, 1.0, 2.0];
/// The merge's default noise model: 11 760 e⁻ at full scale, 4 e⁻ read.
const FULL_E: f64 = 11_760.0;

/// Radiance over four decades.
fn radiance(p: usize) -> f64 {
    10f64.powf(-2.5 + 4.0 * p as f64 / (W * H) as f64)
}

/// The 40×40 patch at (100, 60): where something moved in frame 2.
fn in_patch(p: usize) -> bool {
    let (x, y) = (p as u32 % W, p as u32 / W);
    (100..140).contains(&x) && (60..100).contains(&y)
}

/// Writes the bracket: shot and read noise as the default model says,
/// then gamma 2.2 to 8 bits. Frame `moved` sees 3× the radiance in the
/// patch; frame `own_curve` is encoded with gamma 1.8 instead.
fn write(dir: &Path, moved: Option<usize>, own_curve: Option<usize>) -> PathBuf {
    let mut rng = Rng::new(7);
    let mut list = String::new();
    for (j, t) in TIMES.iter().enumerate() {
        let gamma = if own_curve == Some(j) { 1.8 } else { 2.2 };
        let pixels = (0..(W * H) as usize)
            .flat_map(|p| {
                let l = radiance(p) * if moved == Some(j) && in_patch(p) { 3.0 } else { 1.0 };
                let e = (l * t).min(1.5) * FULL_E;
                let e = e + e.sqrt() * rng.normal() + 4.0 * rng.normal();
                let y = (e / FULL_E).clamp(0.0, 1.0).powf(1.0 / gamma);
                [(y * 255.0).round() as u16; 3]
            })
            .collect();
        crate::common::write_synthetic_frame(dir, j, (W, H), 8, pixels);
        list += &format!("f{j}.png {t:e}\n");
    }
    std::fs::write(dir.join("list.txt"), list).unwrap();
    dir.join("list.txt")
}

fn merge(moved: Option<usize>, own_curve: Option<usize>) -> Radiance {
    let d = tempfile::tempdir().unwrap();
    let stack = ExposureStack::read(&write(d.path(), moved, own_curve)).unwrap();
    stack_to_radiance(&stack, None, &RecoverOptions::default(), &MergeOptions::default()).unwrap()
}

/// Median relative error (green, one global scale) over the pixels `keep` admits.
fn median_error(r: &Radiance, keep: impl Fn(usize) -> bool) -> f64 {
    let m = &r.map;
    let e = crate::hdr_extremes::scaled_errors(m, &radiance, &|p| keep(p) && m.flags[p] & 3 == 0);
    e[e.len() / 2]
}

#[test]
fn frames_that_agree_lose_almost_nothing() {
    let r = merge(None, None);
    let lost: u64 = r.map.meta.outliers.iter().map(|e| e.0).sum();
    println!("{lost}: {}", r.outliers);
    // 5σ: about one false alarm in 1.7 million under the noise model; the
    // recovered curve's own error adds a few.
    assert!(lost < 200, "{lost} outliers: {}", r.outliers);
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
}

#[test]
fn a_patch_that_moved_in_one_frame_is_left_out_and_flagged() {
    let clean = merge(None, None);
    let r = merge(Some(2), None);
    let patch = (0..(W * H) as usize).filter(|&p| in_patch(p)).count();
    // The patch's pixels that frame 2 measured are flagged, and the
    // radiance there is the other frames': within the clean merge's error.
    let flagged = (0..(W * H) as usize)
        .filter(|&p| in_patch(p) && r.map.flags[p] & FLAG_OUTLIER != 0)
        .count();
    println!("{}; {flagged} of {patch} patch pixels flagged", r.outliers);
    let o = &r.map.meta.outliers;
    assert!(
        o[2].0
            > o.iter()
                .enumerate()
                .filter(|(j, _)| *j != 2)
                .map(|(_, e)| e.0)
                .sum::<u64>()
                * 10,
        "{o:?}"
    );
    assert!(flagged > patch / 4, "{flagged} of {patch}");
    let (ours, base) = (median_error(&r, in_patch), median_error(&clean, in_patch));
    assert!(
        ours < 2.0 * base + 0.002,
        "patch error {ours} vs {base} without the motion"
    );
    // A patch of 2.6% of the frame is not the whole frame.
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    assert!(r.outliers.contains("f2.png"), "{}", r.outliers);
}

#[test]
fn a_frame_with_its_own_curve_is_named() {
    let r = merge(None, Some(3));
    println!("{}; {:?}", r.outliers, r.warnings);
    // Named first (the worst share); a neighbour whose pixels the bent
    // curve then misplaces may follow (measured: f3 86%, f2 8%).
    assert!(r.warnings[0].starts_with("f3.png disagrees"), "{:?}", r.warnings);
    let share = |j: usize| r.map.meta.outliers[j].0 as f64 / r.map.meta.outliers[j].1 as f64;
    assert!(share(3) > 0.5, "{}", share(3));
}

/// Split-half disagreement of a simulated capture: the even and the odd
/// stops merged apart (each its own recovered response), the median of
/// |ratio / median ratio − 1| over pixels both measured (green), and the
/// whole capture's outlier share.
fn split_half(extra: &str) -> (f64, f64) {
    let dir = tempfile::tempdir().unwrap();
    // No settle ratio check: it assumes one curve for every exposure, which
    // is exactly what this camera breaks.
    let mut t: toml::Table = crate::common::small_config_text(extra).parse().unwrap();
    t["profile"].as_table_mut().unwrap().remove("response");
    let cfg = lightprobe::config::Config::parse(&toml::to_string(&t).unwrap(), Path::new("t.toml")).unwrap();
    let (s, _) = crate::common::capture(&cfg, dir.path()).unwrap();
    let stack = ExposureStack::read(&s.dir.join("manifest.json")).unwrap();
    let half = |parity: usize| {
        let mut h = stack.clone();
        h.frames = stack
            .frames
            .iter()
            .enumerate()
            .filter(|(j, _)| j % 2 == parity)
            .map(|(_, f)| f.clone())
            .collect();
        stack_to_radiance(&h, None, &RecoverOptions::default(), &MergeOptions::default())
            .unwrap()
            .map
    };
    let (a, b) = (half(0), half(1));
    let mut r: Vec<f64> = (0..a.pixels.len())
        .filter(|&p| a.flags[p] & 3 == 0 && b.flags[p] & 3 == 0)
        .map(|p| a.pixels[p][1] as f64 / b.pixels[p][1] as f64)
        .collect();
    r.sort_by(f64::total_cmp);
    let m = r[r.len() / 2];
    let mut e: Vec<f64> = r.iter().map(|v| (v / m - 1.0).abs()).collect();
    e.sort_by(f64::total_cmp);
    let whole = stack_to_radiance(&stack, None, &RecoverOptions::default(), &MergeOptions::default()).unwrap();
    let o = &whole.map.meta.outliers;
    let share = o.iter().map(|e| e.0).sum::<u64>() as f64 / o.iter().map(|e| e.1).sum::<u64>().max(1) as f64;
    (e[e.len() / 2], share)
}

/// The simulator's in-camera processing that varies with exposure
/// (`exposure_tone`) makes its brackets disagree the way real ones do:
/// the halves of a bracket part, and the merge finds the frames out.
#[test]
fn in_camera_processing_that_varies_with_exposure_parts_the_halves() {
    let (plain, plain_share) = split_half("");
    let (toned, toned_share) = split_half("[sim.sensor]\nexposure_tone = 0.1\n");
    println!(
        "split-half median: plain {plain:.4}, toned {toned:.4}; outlier share {plain_share:.5} vs {toned_share:.5}"
    );
    // Measured: 1.13% → 2.01%, and 0.006% → 0.044% of observations.
    assert!(toned > 1.5 * plain, "{toned} vs {plain}");
    assert!(
        toned_share > 4.0 * plain_share.max(1e-5),
        "{toned_share} vs {plain_share}"
    );
}
