//! The HMD: profiles, stereo disparity, and the lens pre-distortion mesh
//! against the analytic lens model.

use glam::{DMat3, DVec2, DVec3};
use lightprobe::envmap::LatLongMap;
use lightprobe::geom::Rigid;
use lightprobe::render::gpu::Gpu;
use lightprobe::render::hmd::{Eye, HmdProfile};
use lightprobe::render::mesh::Mesh;
use lightprobe::render::shade::Object;
use lightprobe::render::warp::{distortion_mesh, Stereo, GRID_X, GRID_Y};

fn flat(level: f32) -> LatLongMap {
    LatLongMap::new(8, 4, vec![[level; 3]; 32])
}

/// A smaller profile for the GPU tests (same field of view).
fn small(k1: f64, k2: f64) -> HmdProfile {
    let mut p = HmdProfile::builtin();
    p.eye.width = 320;
    p.eye.height = 180;
    for i in [&mut p.left, &mut p.right] {
        i.fx = 160.0;
        i.fy = 160.0;
        i.cx = 159.5;
        i.cy = 89.5;
    }
    p.lens.k1 = k1;
    p.lens.k2 = k2;
    p
}

#[test]
fn profiles_are_checked_and_errors_name_the_key() {
    let p = HmdProfile::builtin();
    assert_eq!((p.eye.width, p.eye.height), (1280, 720));
    let text = include_str!("../../configs/hmd.toml");
    let path = std::path::Path::new("hmd.toml");
    for (from, to, key) in [
        ("ipd_m = 0.064", "ipd_m = -0.064", "ipd_m"),
        ("fx = 640.0", "fx = 0.0", "left"),
        ("k1 = 0.22", "k1 = nan", "lens"),
        ("width = 1280", "width = 0", "eye"),
        ("k2 = 0.24", "k2 = 0.24\nk3 = 1.0", "k3"),
    ] {
        let err = HmdProfile::parse(&text.replacen(from, to, 1), path)
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{err}");
    }
}

#[test]
fn the_distortion_mesh_is_within_a_quarter_pixel_of_the_lens_model() {
    let p = HmdProfile::builtin();
    let (verts, _) = distortion_mesh(&p, Eye::Left);
    let (w, h) = (p.eye.width as f64, p.eye.height as f64);
    let row = (GRID_X + 1) as usize;
    let mut worst = 0.0f64;
    // Cell centres: the mean of the four corners (linear across the quad's
    // triangles) against the exact pre-distortion.
    for j in 0..GRID_Y as usize {
        for i in 0..GRID_X as usize {
            let v = |a: usize| DVec2::new(verts[a][2] as f64, verts[a][3] as f64);
            let a = j * row + i;
            let mid = (v(a + 1) + v(a + row)) / 2.0;
            let d = DVec2::new(
                (i as f64 + 0.5) * w / GRID_X as f64,
                (j as f64 + 0.5) * h / GRID_Y as f64,
            ) - 0.5;
            let exact = p.predistort(Eye::Left, d);
            // Only where the display shows the image (elsewhere it is black).
            if exact.x >= 0.0 && exact.y >= 0.0 && exact.x <= w - 1.0 && exact.y <= h - 1.0 {
                worst = worst.max((mid - exact).length());
            }
        }
    }
    println!(
        "distortion mesh: worst {worst:.4} px from the lens model at the centres of the cells that show the image"
    );
    assert!(worst < 0.25, "{worst}");
    // The centre is fixed; the edge is pulled in from outside (barrel).
    let c = DVec2::new(p.left.cx, p.left.cy);
    assert!((p.predistort(Eye::Left, c) - c).length() < 1e-9);
    assert!(p.predistort(Eye::Left, DVec2::new(0.0, c.y)).x < -50.0);
}

/// The display pixel that shows source point `s` (inverts the pre-distortion
/// by fixed-point iteration).
fn display_of(p: &HmdProfile, s: DVec2) -> DVec2 {
    let c = DVec2::new(p.left.cx, p.left.cy);
    let mut d = s;
    for _ in 0..100 {
        let r2 = ((d - c) / p.left.fx).length_squared();
        d = c + (s - c) / (1.0 + p.lens.k1 * r2 + p.lens.k2 * r2 * r2);
    }
    d
}

fn centroid(img: &[[f32; 4]], w: usize, x0: usize, x1: usize, f: impl Fn(&[f32; 4]) -> f64) -> DVec2 {
    let (mut s, mut n) = (DVec2::ZERO, 0.0);
    for (k, px) in img.iter().enumerate() {
        let (x, y) = (k % w, k / w);
        if x >= x0 && x < x1 {
            let v = f(px);
            s += DVec2::new((x - x0) as f64, y as f64) * v;
            n += v;
        }
    }
    s / n
}

#[test]
fn a_point_in_the_eye_image_shows_where_the_lens_model_puts_it() {
    let gpu = Gpu::headless().expect("a Vulkan adapter (lavapipe)");
    let p = small(0.22, 0.24);
    let (w, h) = (p.eye.width as usize, p.eye.height as usize);
    let mut stereo = Stereo::new(&gpu, &p, &flat(1.0)).unwrap();
    // A bright 2×2 block off-centre (its centre at (230.5, 40.5)).
    let s = DVec2::new(230.5, 40.5);
    let mut video = vec![[0.0f32; 3]; w * h];
    for (x, y) in [(230, 40), (231, 40), (230, 41), (231, 41)] {
        video[y * w + x] = [1.0; 3];
    }
    for eye in [Eye::Left, Eye::Right] {
        stereo.eye(eye).set_background(&video).unwrap();
    }
    let out = stereo.render(&[], 1).unwrap();
    let want = display_of(&p, s);
    for (name, x0) in [("left", 0), ("right", w)] {
        let got = centroid(&out, 2 * w, x0, x0 + w, |px| px[0] as f64);
        println!("{name} eye: source {s} shows at {got:.2}, lens model {want:.2}");
        assert!((got - want).length() < 0.5, "{got} vs {want}");
    }
}

#[test]
fn the_eyes_see_an_object_with_the_disparity_of_their_baseline() {
    let gpu = Gpu::headless().expect("a Vulkan adapter (lavapipe)");
    let p = small(0.0, 0.0);
    let (w, h) = (p.eye.width as usize, p.eye.height as usize);
    let mut stereo = Stereo::new(&gpu, &p, &flat(1.0)).unwrap();
    for eye in [Eye::Left, Eye::Right] {
        stereo.eye(eye).set_background(&vec![[0.0; 3]; w * h]).unwrap();
    }
    let sphere = Mesh::sphere(0.1, 32, 64);
    let z = 2.0;
    let obj = Object::new(
        &sphere,
        Rigid {
            rotation: DMat3::IDENTITY,
            translation: DVec3::new(0.0, 0.0, z),
        },
        DMat3::IDENTITY,
    );
    let out = stereo.render(&[obj], 4).unwrap();
    let cov = |px: &[f32; 4]| px[3] as f64;
    let (l, r) = (centroid(&out, 2 * w, 0, w, cov), centroid(&out, 2 * w, w, 2 * w, cov));
    let want = p.left.fx * p.ipd_m / z;
    println!("disparity {:.2} px (fx·ipd/z = {want:.2})", l.x - r.x);
    assert!((l.x - r.x - want).abs() < 0.3, "{} vs {want}", l.x - r.x);
    assert!((l.y - r.y).abs() < 0.1);
}

/// The live profiles: the simulated HMD's reads its measured cameras (the
/// head frame is the left eye's, the right eye at the measured extrinsics),
/// the V4L2 example is valid once its calibration files exist, and bad
/// values of the new sections name their key.
#[test]
fn live_profiles_read_their_measured_cameras_and_errors_name_the_key() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let p = HmdProfile::load(&root.join("configs/hmd-sim.toml")).unwrap();
    let m = p.measured.as_ref().expect("[cameras] read");
    assert_eq!((m.cameras[0].width, m.cameras[0].height), (320, 240));
    assert_eq!(p.left.fx, m.cameras[0].fx, "the eye's pinhole is its calibration's");
    assert_eq!(p.eye_from_head(Eye::Right), m.right_from_left);
    let b = m.right_from_left.translation.length();
    assert!((b - 0.064).abs() < 0.001, "measured baseline {b}");
    assert!(p.sim.is_some() && p.video.is_none());
    // The V4L2 example, with stand-in calibration files where it names them.
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(root.join("configs/hmd-v4l2.toml"), dir.path().join("hmd-v4l2.toml")).unwrap();
    let text = std::fs::read_to_string(root.join("configs/hmd-v4l2.toml")).unwrap();
    let err = HmdProfile::load(&dir.path().join("hmd-v4l2.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("camera.yml"), "missing calibration named: {err}");
    for e in ["left", "right"] {
        let d = dir.path().join("hmd-v4l2").join(e);
        std::fs::create_dir_all(&d).unwrap();
        let yml = std::fs::read_to_string(root.join(format!("configs/hmd-sim/{e}/camera.yml"))).unwrap();
        std::fs::write(
            d.join("camera.yml"),
            yml.replace("image_width: 320", "image_width: 640")
                .replace("image_height: 240", "image_height: 480"),
        )
        .unwrap();
        std::fs::copy(
            root.join(format!("configs/hmd-sim/{e}/response.csv")),
            d.join("response.csv"),
        )
        .unwrap();
    }
    std::fs::copy(
        root.join("configs/hmd-sim/stereo.yml"),
        dir.path().join("hmd-v4l2/stereo.yml"),
    )
    .unwrap();
    let v = HmdProfile::load(&dir.path().join("hmd-v4l2.toml")).unwrap();
    assert_eq!(v.video.as_ref().unwrap().devices.len(), 2);
    let path = dir.path().join("hmd-v4l2.toml");
    for (from, to, key) in [
        ("fps = 30", "fps = 0", "video.fps"),
        ("hold_ms = 100", "hold_ms = -1", "live.hold_ms"),
        ("max_samples = 4", "max_samples = 0", "live.max_samples"),
        ("side_m = 0.1", "side_m = 0", "live.marker.side_m"),
        (
            "width = 640\nheight = 480\nfps",
            "width = 320\nheight = 480\nfps",
            "video",
        ),
        (
            "\n[cameras]",
            "\n[left]\nfx = 1.0\nfy = 1.0\ncx = 0.0\ncy = 0.0\n[cameras]",
            "not both",
        ),
    ] {
        let changed = text.replacen(from, to, 1);
        assert_ne!(changed, text, "{from}");
        let err = HmdProfile::parse(&changed, &path).unwrap_err().to_string();
        assert!(err.contains(key), "{key}: {err}");
    }
}
