//! Merge memory: nine 6000×4000 frames must merge in under 1.5 GB RSS
//! (the memory target). Slow (it writes ~0.5 GB of PNGs), so ignored by default:
//! `cargo test --release --test integration -- --ignored nine_24_megapixel`.
//! Both runs, with `--response` and recovering the response first, stream
//! the frames (measured peaks in the README).

use std::process::Command;
use std::time::Duration;

use lightprobe::hdr::Response;
use lightprobe::image::Frame;
use lightprobe::io::png::write_frame_png;

fn peak_rss_kib(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

#[test]
#[ignore = "slow: writes nine 24-megapixel PNGs and merges them (about a minute)"]
fn nine_24_megapixel_frames_merge_in_under_1_5_gb() {
    let d = tempfile::tempdir().unwrap();
    let (w, h) = (6000u32, 4000u32);
    let mut list = String::new();
    for j in 0..9 {
        let t = 0.001 * 2f64.powi(j);
        let pixels = (0..w * h)
            .flat_map(|p| {
                let l = 10f64.powf(-1.0 + 4.0 * (p % w) as f64 / w as f64);
                [((l * t).min(1.0).powf(1.0 / 2.2) * 255.0).round() as u16; 3]
            })
            .collect();
        let f = Frame {
            seq: j as u64,
            timestamp: Duration::ZERO,
            width: w,
            height: h,
            bit_depth: 8,
            pixels,
            reported: None,
        };
        write_frame_png(&d.path().join(format!("f{j}.png")), &f).unwrap();
        list += &format!("f{j}.png {t}\n");
    }
    std::fs::write(d.path().join("list.txt"), list).unwrap();
    Response::from_inverse(8, |y| y.powf(2.2))
        .write_csv(&d.path().join("r.csv"))
        .unwrap();
    // With a known response (the merge alone), and recovering it first: both
    // stream the frames, one in memory at a time.
    for recover in [false, true] {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_lightprobe"));
        cmd.args(["merge", "--list"])
            .arg(d.path().join("list.txt"))
            .arg("--out")
            .arg(d.path().join("out.exr"));
        if !recover {
            cmd.arg("--response").arg(d.path().join("r.csv"));
        }
        let mut child = cmd.spawn().unwrap();
        let mut peak = 0;
        let status = loop {
            if let Some(kib) = peak_rss_kib(child.id()) {
                peak = peak.max(kib);
            }
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        assert!(status.success(), "recover: {recover}");
        eprintln!("recover: {recover}: peak RSS {:.0} MiB", peak as f64 / 1024.0);
        assert!(peak < 1536 * 1024, "recover: {recover}: peak RSS {} MiB", peak / 1024);
    }
}
