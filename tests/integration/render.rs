//! The renderer's diffuse pass on wgpu (lavapipe in CI): white furnace,
//! silhouette against the projected mesh, a single light's side.

use glam::{DMat3, DVec2, DVec3};
use lightprobe::envmap::LatLongMap;
use lightprobe::geom::{CameraModel, Rigid};
use lightprobe::render::gpu::Gpu;
use lightprobe::render::mesh::Mesh;
use lightprobe::render::shade::{render_diffuse, Object};

fn setup() -> (Gpu, CameraModel, Mesh, Rigid) {
    let gpu = Gpu::headless().expect("a Vulkan adapter (lavapipe: mesa-vulkan-drivers)");
    println!("renderer on {}", gpu.name);
    let cam = CameraModel::ideal(320, 240, 300.0);
    let sphere = Mesh::sphere(0.2, 32, 64);
    // 1 m ahead, a little right and up of the axis.
    let pose = Rigid {
        rotation: DMat3::IDENTITY,
        translation: DVec3::new(0.07, -0.04, 1.0),
    };
    (gpu, cam, sphere, pose)
}

/// The test sphere at its pose, world frame = camera frame, untextured.
fn posed<'a>(sphere: &'a Mesh, pose: Rigid, albedo: [f32; 3], specular: f32) -> Object<'a> {
    Object {
        mesh: sphere,
        cam_from_object: pose,
        world_from_object: DMat3::IDENTITY,
        albedo,
        specular,
        texture: None,
        probe: 0,
    }
}

/// A frame loop over a black background, lit by `diffuse`.
fn on_black<'g>(gpu: &'g Gpu, cam: &CameraModel, diffuse: &LatLongMap) -> lightprobe::render::shade::Renderer<'g> {
    let mut r = lightprobe::render::shade::Renderer::new(gpu, cam, diffuse).unwrap();
    r.set_background(&vec![[0.0f32; 3]; (cam.width * cam.height) as usize])
        .unwrap();
    r
}

fn map_of(f: impl Fn(DVec3) -> f32) -> LatLongMap {
    crate::common::latlong_of(64, 32, f)
}

#[test]
fn white_furnace_gives_albedo_times_l_over_the_background() {
    let (gpu, cam, sphere, pose) = setup();
    let l = 2.0;
    let albedo = [1.0, 0.5, 0.25];
    let bg = vec![[0.3f32; 3]; 320 * 240];
    let obj = posed(&sphere, pose, albedo, 0.0);
    let img = render_diffuse(&gpu, &cam, &bg, &[obj], &map_of(|_| l)).unwrap();
    let covered: Vec<&[f32; 4]> = img.iter().filter(|p| p[3] == 1.0).collect();
    assert!(covered.len() > 5000, "{} covered pixels", covered.len());
    for p in &covered {
        for c in 0..3 {
            assert!((p[c] / (albedo[c] * l) - 1.0).abs() < 0.02, "{p:?}");
        }
    }
    assert!(img.iter().filter(|p| p[3] == 0.0).all(|p| p[..3] == [0.3, 0.3, 0.3]));
}

/// Pixel-centre coverage of the projected triangles (OpenCV pixel centres).
fn cpu_mask(cam: &CameraModel, mesh: &Mesh, pose: &Rigid) -> Vec<bool> {
    let (w, h) = (cam.width as i64, cam.height as i64);
    let mut mask = vec![false; (w * h) as usize];
    let q: Vec<Option<DVec2>> = mesh
        .positions
        .iter()
        .map(|p| cam.project(pose.apply(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))))
        .collect();
    for t in mesh.indices.chunks_exact(3) {
        let (Some(a), Some(b), Some(c)) = (q[t[0] as usize], q[t[1] as usize], q[t[2] as usize]) else {
            continue;
        };
        let edge = |p: DVec2, q: DVec2, r: DVec2| (q.x - p.x) * (r.y - p.y) - (q.y - p.y) * (r.x - p.x);
        let area = edge(a, b, c);
        if area.abs() < 1e-12 {
            continue;
        }
        let (x0, x1) = (
            a.x.min(b.x).min(c.x).floor() as i64,
            a.x.max(b.x).max(c.x).ceil() as i64,
        );
        let (y0, y1) = (
            a.y.min(b.y).min(c.y).floor() as i64,
            a.y.max(b.y).max(c.y).ceil() as i64,
        );
        for y in y0.max(0)..=y1.min(h - 1) {
            for x in x0.max(0)..=x1.min(w - 1) {
                let p = DVec2::new(x as f64, y as f64);
                let (e0, e1, e2) = (edge(b, c, p) / area, edge(c, a, p) / area, edge(a, b, p) / area);
                if e0 >= 0.0 && e1 >= 0.0 && e2 >= 0.0 {
                    mask[(y * w + x) as usize] = true;
                }
            }
        }
    }
    mask
}

#[test]
fn the_silhouette_matches_the_projected_mesh_within_a_pixel() {
    let (gpu, cam, sphere, pose) = setup();
    let bg = vec![[0.0f32; 3]; 320 * 240];
    let obj = posed(&sphere, pose, [1.0; 3], 0.0);
    let img = render_diffuse(&gpu, &cam, &bg, &[obj], &map_of(|_| 1.0)).unwrap();
    let cpu = cpu_mask(&cam, &sphere, &pose);
    let (w, h) = (320i64, 240i64);
    let mut mismatched = 0;
    for y in 0..h {
        for x in 0..w {
            let k = (y * w + x) as usize;
            if (img[k][3] == 1.0) != cpu[k] {
                mismatched += 1;
                // Only on the outline: some 8-neighbour is on the other side.
                let boundary = (-1..=1).any(|dy| {
                    (-1..=1).any(|dx| {
                        let (xx, yy) = (x + dx, y + dy);
                        xx >= 0 && yy >= 0 && xx < w && yy < h && cpu[(yy * w + xx) as usize] != cpu[k]
                    })
                });
                assert!(boundary, "pixel ({x}, {y}) differs more than a pixel from the outline");
            }
        }
    }
    let covered = cpu.iter().filter(|v| **v).count();
    println!("silhouette: {mismatched} outline pixels differ of {covered} covered");
    assert!(mismatched * 50 < covered, "{mismatched} of {covered}");
}

#[test]
fn a_single_light_lights_the_side_facing_it() {
    let (gpu, cam, sphere, pose) = setup();
    let bg = vec![[0.0f32; 3]; 320 * 240];
    // A light towards camera-frame +x (the world frame here): E(n)/π ∝ max(0, n·l).
    let l = DVec3::X;
    let obj = posed(&sphere, pose, [0.8; 3], 0.0);
    let img = render_diffuse(&gpu, &cam, &bg, &[obj], &map_of(|n| n.dot(l).max(0.0) as f32)).unwrap();
    let centre_x = cam.project(pose.translation).unwrap().x;
    let (mut right, mut left) = (Vec::new(), Vec::new());
    for (k, p) in img.iter().enumerate() {
        if p[3] == 1.0 {
            let x = (k % 320) as f64;
            if x > centre_x + 5.0 {
                right.push(p[0]);
            } else if x < centre_x - 5.0 {
                left.push(p[0]);
            }
        }
    }
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    println!("lit side {:.3}, far side {:.3}", mean(&right), mean(&left));
    assert!(
        mean(&right) > 0.2 && mean(&left) < 0.01 * mean(&right),
        "{} {}",
        mean(&right),
        mean(&left)
    );
}

#[test]
fn new_probes_from_the_pipeline_channel_swap_in_without_a_hitch() {
    use lightprobe::render::live::{channel, newest, Illumination};
    let (gpu, cam, sphere, pose) = setup();
    let obj = posed(&sphere, pose, [1.0; 3], 0.0);
    let mut r = on_black(&gpu, &cam, &map_of(|_| 1.0));
    // The pipeline: a new capture every ~8 frames, of another size and
    // level each time, sent from its own thread.
    let (tx, rx) = channel(2);
    let sender = std::thread::spawn(move || {
        for k in 0..5u32 {
            std::thread::sleep(std::time::Duration::from_millis(60));
            let (w, h) = (32 << (k % 2), 16 << (k % 2));
            let ill = Illumination {
                name: format!("capture {k}"),
                position: DVec3::ZERO,
                diffuse: LatLongMap::new(w, h, vec![[2.0 + k as f32; 3]; (w * h) as usize]),
                glossy: None,
                lights: Vec::new(),
            };
            if tx.send(ill).is_err() {
                break;
            }
        }
    });
    let level = |img: &[[f32; 4]]| img.iter().find(|p| p[3] == 1.0).map(|p| p[0]).unwrap();
    let (mut times, mut swaps, mut seen) = (Vec::new(), Vec::new(), Vec::new());
    let mut expect = 1.0;
    for frame in 0..400 {
        let t = std::time::Instant::now();
        let swapped = match newest(&rx) {
            Ok(Some(ill)) => {
                r.swap_in(&ill).unwrap();
                expect = ill.diffuse.pixels[0][0];
                seen.push(ill.name);
                true
            }
            Ok(None) => false,
            Err(_) => break,
        };
        let img = r.render(std::slice::from_ref(&obj)).unwrap();
        // The frame after a swap already shows the new probe.
        assert!(
            (level(&img) - expect).abs() < 1e-3,
            "frame {frame}: {} vs {expect}",
            level(&img)
        );
        let ms = t.elapsed().as_secs_f64() * 1e3;
        if frame > 0 {
            times.push(ms);
            if swapped {
                swaps.push(ms);
            }
        }
    }
    sender.join().unwrap();
    assert!(
        !swaps.is_empty() && seen.last().map(String::as_str) == Some("capture 4"),
        "{seen:?}"
    );
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let worst_swap = swaps.iter().cloned().fold(0.0, f64::max);
    let (m_all, m_swap) = (median(&mut times), median(&mut swaps));
    println!(
        "hot swap: {} swaps over {} frames; swap frames median {m_swap:.2} ms, worst {worst_swap:.2} ms; all frames median {m_all:.2} ms (ratio {:.2})",
        swaps.len(),
        times.len() + 1,
        m_swap / m_all
    );
    // The median, not the worst: a shared CI machine's scheduling noise is
    // not the renderer's (the worst is reported above).
    assert!(m_swap < 2.0 * m_all, "swap frames {m_swap} ms against {m_all} ms");
}

#[test]
fn accumulation_error_falls_as_samples_increase() {
    let (gpu, cam, sphere, pose) = setup();
    let obj = posed(&sphere, pose, [1.0; 3], 0.0);
    let mut r = on_black(&gpu, &cam, &map_of(|_| 1.0));
    // The reference: 256 samples of the coverage (white object on black).
    let reference = r.render_accumulated(std::slice::from_ref(&obj), 256).unwrap();
    let mut err = |n: u32| {
        let img = r.render_accumulated(std::slice::from_ref(&obj), n).unwrap();
        let se: f64 = img
            .iter()
            .zip(&reference)
            .map(|(a, b)| ((a[3] - b[3]) as f64).powi(2))
            .sum();
        (se / img.len() as f64).sqrt()
    };
    let e: Vec<f64> = [1, 4, 16, 64].iter().map(|&n| err(n)).collect();
    println!(
        "accumulation RMS coverage error against 256 samples: N=1 {:.5}, 4 {:.5}, 16 {:.5}, 64 {:.5}",
        e[0], e[1], e[2], e[3]
    );
    assert!(e.windows(2).all(|w| w[1] < w[0]), "{e:?}");
    assert!(e[2] < 0.4 * e[0], "{e:?}");
}

#[test]
fn a_glossy_object_reflects_the_glossy_map_by_the_reflection_direction() {
    let (gpu, cam, sphere, pose) = setup();
    let obj = posed(&sphere, pose, [0.5; 3], 0.3);
    let mut r = on_black(&gpu, &cam, &map_of(|_| 1.0));
    // White furnace: albedo·L_d + k_s·L_g everywhere.
    r.set_glossy(&map_of(|_| 2.0)).unwrap();
    let img = r.render(std::slice::from_ref(&obj)).unwrap();
    assert!(
        img.iter().filter(|p| p[3] == 1.0).all(|p| (p[0] - 1.1).abs() < 0.02),
        "furnace"
    );
    // A bright patch back towards the camera (−z here): the highlight sits
    // where the sphere faces the camera, at its projected centre.
    r.set_glossy(&map_of(|d| if d.dot(-DVec3::Z) > 0.99 { 50.0 } else { 0.0 }))
        .unwrap();
    let img = r.render(std::slice::from_ref(&obj)).unwrap();
    let (k, _) = img.iter().enumerate().max_by(|a, b| a.1[0].total_cmp(&b.1[0])).unwrap();
    let peak = DVec2::new((k % 320) as f64, (k / 320) as f64);
    // The point whose normal bisects the view ray and −z: close to the
    // projected centre for a sphere 1 m away.
    let centre = cam.project(pose.translation).unwrap();
    println!("glossy highlight at {peak}, sphere centre at {centre}");
    assert!((peak - centre).length() < 6.0, "{peak} vs {centre}");
}

#[test]
fn the_skin_texture_multiplies_the_albedo_by_texture_coordinates() {
    use lightprobe::image::Image;
    use lightprobe::render::mesh::load_albedo;
    let (gpu, cam, sphere, pose) = setup();
    let bg = vec![[0.0f32; 3]; 320 * 240];
    // A constant texture: the furnace gives texture × L.
    let flat = Image {
        width: 2,
        height: 2,
        pixels: vec![[0.25, 0.5, 1.0]; 4],
    };
    let obj = Object {
        mesh: &sphere,
        cam_from_object: pose,
        world_from_object: DMat3::IDENTITY,
        albedo: [1.0; 3],
        specular: 0.0,
        texture: Some(&flat),
        probe: 0,
    };
    let img = render_diffuse(&gpu, &cam, &bg, &[obj], &map_of(|_| 2.0)).unwrap();
    let covered: Vec<&[f32; 4]> = img.iter().filter(|p| p[3] == 1.0).collect();
    assert!(covered.len() > 5000);
    for p in covered {
        assert!(
            (p[0] - 0.5).abs() < 0.01 && (p[1] - 1.0).abs() < 0.01 && (p[2] - 2.0).abs() < 0.02,
            "{p:?}"
        );
    }
    // The shared textured box: its logo shows (the covered pixels vary), and
    // the texture's sRGB is decoded to linear.
    let path = crate::common::test_data("valid/meshes/BoxTextured/BoxTextured.gltf");
    let boxed = Mesh::load(&path).unwrap();
    let tex = load_albedo(boxed.albedo_texture.as_ref().unwrap()).unwrap();
    assert!(tex.pixels.iter().all(|p| p.iter().all(|v| (0.0..=1.0).contains(v))));
    let turn = DMat3::from_rotation_y(0.6) * DMat3::from_rotation_x(0.5);
    let obj = Object {
        mesh: &boxed,
        cam_from_object: Rigid {
            rotation: turn * 0.3,
            translation: DVec3::new(0.0, 0.0, 1.0),
        },
        world_from_object: turn,
        albedo: [1.0; 3],
        specular: 0.0,
        texture: Some(&tex),
        probe: 0,
    };
    let img = render_diffuse(&gpu, &cam, &bg, &[obj], &map_of(|_| 1.0)).unwrap();
    let g: Vec<f32> = img.iter().filter(|p| p[3] == 1.0).map(|p| p[1]).collect();
    let mean = g.iter().sum::<f32>() / g.len() as f32;
    let sd = (g.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / g.len() as f32).sqrt();
    println!("textured box: {} px, green mean {mean:.3}, sd {sd:.3}", g.len());
    assert!(g.len() > 3000 && sd > 0.1 * mean, "{sd} vs {mean}");
}

/// Mean SSIM (Wang et al. 2004) of two grey images over 8 × 8 windows with
/// stride 4, on luma in [0, 1]: C1 = (0.01)², C2 = (0.03)².
fn ssim(a: &[f32], b: &[f32], w: usize, h: usize) -> f64 {
    let (c1, c2) = (1e-4, 9e-4);
    let mut total = 0.0;
    let mut n = 0.0;
    for y in (0..h.saturating_sub(8)).step_by(4) {
        for x in (0..w.saturating_sub(8)).step_by(4) {
            let win = |img: &[f32]| -> Vec<f64> { (0..64).map(|k| img[(y + k / 8) * w + x + k % 8] as f64).collect() };
            let (pa, pb) = (win(a), win(b));
            let (ma, mb) = (pa.iter().sum::<f64>() / 64.0, pb.iter().sum::<f64>() / 64.0);
            let va = pa.iter().map(|v| (v - ma).powi(2)).sum::<f64>() / 63.0;
            let vb = pb.iter().map(|v| (v - mb).powi(2)).sum::<f64>() / 63.0;
            let cov = pa.iter().zip(&pb).map(|(p, q)| (p - ma) * (q - mb)).sum::<f64>() / 63.0;
            total += ((2.0 * ma * mb + c1) * (2.0 * cov + c2)) / ((ma * ma + mb * mb + c1) * (va + vb + c2));
            n += 1.0;
        }
    }
    total / n
}

/// A regression guard, not a correctness test (the analytic tests above are
/// those): a textured box and a glossy sphere under a sky-like diffuse map,
/// against `tests/data/golden/scene.png` by SSIM ≥ 0.98 on luma. Regenerate
/// with `UPDATE_GOLDEN=1 cargo test --test integration golden`.
#[test]
fn golden_scene_matches_by_ssim() {
    use lightprobe::render::mesh::load_albedo;
    let (gpu, cam, sphere, pose) = setup();
    let sky = map_of(|d| (0.6 + 0.4 * d.y.max(-0.5)) as f32);
    let path = crate::common::test_data("valid/meshes/BoxTextured/BoxTextured.gltf");
    let boxed = Mesh::load(&path).unwrap();
    let tex = load_albedo(boxed.albedo_texture.as_ref().unwrap()).unwrap();
    let turn = DMat3::from_rotation_y(0.6) * DMat3::from_rotation_x(0.5);
    let cube = Object {
        mesh: &boxed,
        cam_from_object: Rigid {
            rotation: turn * 0.25,
            translation: DVec3::new(-0.25, 0.05, 1.2),
        },
        world_from_object: turn,
        albedo: [1.0; 3],
        specular: 0.0,
        texture: Some(&tex),
        probe: 0,
    };
    let ball = posed(&sphere, pose, [0.6, 0.5, 0.4], 0.2);
    let mut r = on_black(&gpu, &cam, &sky);
    r.set_glossy(&map_of(|d| if d.y > 0.8 { 4.0 } else { 0.3 })).unwrap();
    let img = r.render_accumulated(&[cube, ball], 4).unwrap();
    // sRGB-encoded 8-bit, as a viewer would show it.
    let srgb = |v: f32| {
        let v = v.clamp(0.0, 1.0);
        let e = if v <= 0.003_130_8 {
            12.92 * v
        } else {
            1.055 * v.powf(1.0 / 2.4) - 0.055
        };
        (e * 255.0).round() as u8
    };
    let rgb: Vec<u8> = img.iter().flat_map(|p| [srgb(p[0]), srgb(p[1]), srgb(p[2])]).collect();
    let golden = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden/scene.png");
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
        std::fs::write(&golden, lightprobe::io::png::encode_8bit(320, 240, 3, &rgb).unwrap()).unwrap();
    }
    let want = lightprobe::io::png::read_png(&golden).expect("the golden image (UPDATE_GOLDEN=1 writes it)");
    let luma = |px: &mut dyn Iterator<Item = f32>| -> Vec<f32> {
        let v: Vec<f32> = px.collect();
        v.chunks_exact(3)
            .map(|c| (0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]) / 255.0)
            .collect()
    };
    let a = luma(&mut rgb.iter().map(|v| *v as f32));
    let b = luma(&mut want.pixels.iter().map(|v| *v as f32));
    let s = ssim(&a, &b, 320, 240);
    // The metric can fail: the same render moved by 3 px falls below it.
    let moved: Vec<f32> = (0..a.len())
        .map(|k| if k % 320 >= 3 { a[k - 3] } else { 0.0 })
        .collect();
    let s_moved = ssim(&moved, &b, 320, 240);
    assert!(
        s_moved < 0.98,
        "SSIM of a 3-px shift {s_moved}: the threshold is too loose"
    );
    println!(
        "golden scene: SSIM {s:.4} against {} (a 3-px shift: {s_moved:.4})",
        golden.display()
    );
    assert!(
        s >= 0.98,
        "SSIM {s} < 0.98: a rendering change (UPDATE_GOLDEN=1 to accept it)"
    );
}

#[test]
fn the_papers_blended_passes_equal_the_fused_pass_in_f32() {
    use lightprobe::render::mesh::load_albedo;
    use lightprobe::render::shade::Blend;
    let (gpu, cam, sphere, pose) = setup();
    let path = crate::common::test_data("valid/meshes/BoxTextured/BoxTextured.gltf");
    let boxed = Mesh::load(&path).unwrap();
    let tex = load_albedo(boxed.albedo_texture.as_ref().unwrap()).unwrap();
    let turn = DMat3::from_rotation_y(0.6) * DMat3::from_rotation_x(0.5);
    let cube = Object {
        albedo: [0.9, 0.8, 0.7],
        texture: Some(&tex),
        ..Object::new(
            &boxed,
            Rigid {
                rotation: turn * 0.25,
                translation: DVec3::new(-0.25, 0.05, 1.2),
            },
            turn,
        )
    };
    let ball = posed(&sphere, pose, [0.6, 0.5, 0.4], 0.2);
    let mut r = on_black(&gpu, &cam, &map_of(|d| (0.6 + 0.4 * d.y.max(-0.5)) as f32));
    r.set_glossy(&map_of(|d| if d.y > 0.8 { 4.0 } else { 0.3 })).unwrap();
    let objects = [cube, ball];
    let fused = r.render(&objects).unwrap();
    // lavapipe blends f32 targets; a device that cannot gets a clear error.
    r.set_blend(Blend::Paper).expect("FLOAT32_BLENDABLE on this adapter");
    let passes = r.describe_passes(&objects, 1);
    assert!(
        passes.contains("DST_COLOR, ONE_MINUS_SRC_ALPHA") && passes.contains("glossy (ONE, ONE)"),
        "{passes}"
    );
    let paper = r.render(&objects).unwrap();
    let (mut differ, mut covered) = (0, 0);
    for (a, b) in fused.iter().zip(&paper) {
        assert_eq!(a[3], b[3], "coverage differs");
        if a[3] == 1.0 {
            covered += 1;
            if (0..3).any(|c| (a[c] - b[c]).abs() > 1e-5 * a[c].max(1e-3)) {
                differ += 1;
            }
        }
    }
    // Where two faces meet exactly at a pixel centre, both pass the later
    // passes' EQUAL depth test and blend twice: the multi-pass method's own
    // artefact, on a handful of edge pixels.
    println!("paper's blend against the fused pass: {differ} of {covered} covered pixels differ by more than 1e-5");
    assert!(covered > 5000 && differ * 1000 < covered, "{differ} of {covered}");
}

#[test]
fn a_dual_paraboloid_glossy_map_reflects_like_its_lat_long() {
    use lightprobe::illum::formats::DualParaboloid;
    let (gpu, cam, sphere, pose) = setup();
    let obj = posed(&sphere, pose, [0.2; 3], 0.5);
    // A smooth sky with a brighter zenith and a warm side.
    let f = |d: DVec3| (1.0 + 0.6 * d.y + 0.3 * d.x) as f32;
    let latlong = map_of(f);
    let fine = crate::common::latlong_of(256, 128, f);
    let para = DualParaboloid::from_latlong(&fine, 64).unwrap().to_image();
    let mut r = on_black(&gpu, &cam, &map_of(|_| 1.0));
    r.set_glossy(&latlong).unwrap();
    let a = r.render(std::slice::from_ref(&obj)).unwrap();
    r.set_glossy_paraboloid(0, &para).unwrap();
    let b = r.render(std::slice::from_ref(&obj)).unwrap();
    let mut worst = 0.0f32;
    for (p, q) in a.iter().zip(&b) {
        if p[3] == 1.0 {
            worst = worst.max((p[0] - q[0]).abs() / p[0]);
        }
    }
    println!(
        "glossy from the dual paraboloid against the lat-long: worst {:.2}%",
        100.0 * worst
    );
    assert!(worst < 0.02, "{worst}");
    // Not 2N × N: refused.
    assert!(
        r.set_glossy_paraboloid(0, &latlong.clone()).is_ok(),
        "64 × 32 is 2N × N"
    );
    let square = LatLongMap::new(16, 16, vec![[1.0; 3]; 256]);
    assert!(r.set_glossy_paraboloid(0, &square).is_err());
    assert!(r.set_glossy_paraboloid(5, &para).is_err());
}

/// The option values a session refuses, each a typed error naming its flag.
fn refused_flag(r: Result<lightprobe::render::session::Session<'_>, lightprobe::Error>) -> String {
    match r {
        Err(lightprobe::Error::Invalid { what: flag, detail }) => {
            println!("refused: {flag}: {detail}");
            assert!(!detail.is_empty());
            flag
        }
        Err(e) => panic!("not a bad option value: {e}"),
        Ok(_) => panic!("accepted"),
    }
}

#[test]
fn a_session_built_through_the_library_renders_the_object_like_the_command() {
    use lightprobe::render::session::{GlossyFormat, LiveFeed, Model, Session, SessionOptions};
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = crate::common::capture(&crate::common::small_config(""), dir.path()).unwrap();
    let preview = lightprobe::io::png::read_png(&s.dir.join("preview.png")).unwrap();
    let gpu = Gpu::headless().expect("a Vulkan adapter (lavapipe: mesa-vulkan-drivers)");
    // The bunny, three frames: what `render --mesh bunny.obj --frames 3` does.
    let bunny = crate::common::test_data("valid/meshes/bunny.obj");
    let mut opts = SessionOptions::new(&s.dir);
    opts.mesh = Some(bunny.clone());
    let model = Model::load(opts.mesh.as_deref()).unwrap();
    assert_eq!(model.triangles(), 69666);
    let mut session = Session::new(&opts, &gpu, &model).unwrap();
    assert_eq!(session.size(), (preview.width, preview.height));
    let run = session.run(3).unwrap();
    assert_eq!(run.times_ms.len(), 3);
    let covered = run.image.iter().filter(|p| p[3] == 1.0).count();
    let out = dir.path().join("library.png");
    session.write_png(&run.image, &out).unwrap();
    let img = lightprobe::io::png::read_png(&out).unwrap();
    let differs = img.pixels.iter().zip(&preview.pixels).filter(|(a, b)| a != b).count();
    println!(
        "library session: {covered} covered pixels, {differs} channel values differ from the preview; passes {}; probes {:?}",
        session.passes, session.chosen
    );
    assert!(covered > 500 && differs > 1000, "{covered} {differs}");
    assert!(session.passes.contains("objects"), "{}", session.passes);
    assert_eq!(session.chosen.len(), 1);
    assert!(
        session.chosen[0].0 == 0 && session.chosen[0].1.starts_with("capture-"),
        "{:?}",
        session.chosen
    );
    assert!(!session.is_live() && session.swaps.is_empty());
    // The command line on the same capture writes the same image.
    let cli = dir.path().join("cli.png");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(["render", "--capture"])
        .arg(&s.dir)
        .arg("--mesh")
        .arg(&bunny)
        .args(["--frames", "3", "--out"])
        .arg(&cli)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A still frame has no capture time: no latency figure is printed (it
    // once printed the frame time again as "latency … ms").
    let said = String::from_utf8_lossy(&o.stdout);
    let latency_ms = said
        .split("latency")
        .skip(1)
        .any(|rest| rest.split(';').next().unwrap_or("").contains(" ms"));
    assert!(!latency_ms, "a still render prints no latency: {said}");
    let cli = lightprobe::io::png::read_png(&cli).unwrap();
    let off = cli
        .pixels
        .iter()
        .zip(&img.pixels)
        .filter(|(a, b)| a.abs_diff(**b) > 1)
        .count();
    assert!(
        off == 0 && cli.pixels.len() == img.pixels.len(),
        "{off} channel values differ from the command's"
    );
    // Values that need the scene to judge are refused, naming the flag.
    let sphere = Model::load(None).unwrap();
    let with = |f: &dyn Fn(&mut SessionOptions)| {
        let mut o = SessionOptions::new(&s.dir);
        f(&mut o);
        o
    };
    let cases: Vec<(&str, SessionOptions)> = vec![
        ("--size", with(&|o| o.size = Some(-1.0))),
        ("--at", with(&|o| o.at = Some(vec![0.0, 0.0]))),
        (
            "--glossy-format",
            with(&|o| {
                o.specular = 0.5;
                o.glossy_format = GlossyFormat::Paraboloid;
                o.feed = Some(LiveFeed::Watch(std::path::PathBuf::from("captures")));
            }),
        ),
    ];
    for (flag, o) in &cases {
        assert_eq!(refused_flag(Session::new(o, &gpu, &sphere)), *flag);
    }
    let missing = dir.path().join("no-such-probe");
    let flag = refused_flag(Session::new(
        &with(&|o| o.probes = vec![missing.clone()]),
        &gpu,
        &sphere,
    ));
    assert_eq!(flag, format!("--probe {}", missing.display()));
}

#[test]
fn a_bad_session_option_is_a_typed_error_naming_the_flag() {
    use lightprobe::render::session::{Model, Session, SessionOptions};
    let gpu = Gpu::headless().expect("a Vulkan adapter (lavapipe: mesa-vulkan-drivers)");
    let model = Model::load(None).unwrap();
    // Checked before anything is loaded: the capture need not exist.
    let with = |f: &dyn Fn(&mut SessionOptions)| {
        let mut o = SessionOptions::new("no-such-capture");
        f(&mut o);
        o
    };
    let cases: Vec<(&str, SessionOptions)> = vec![
        ("--samples", with(&|o| o.samples = 0)),
        ("--samples", with(&|o| o.samples = 2000)),
        ("--albedo", with(&|o| o.albedo = 1.5)),
        ("--specular", with(&|o| o.specular = f32::NAN)),
        ("--move", with(&|o| o.motion = Some(vec![0.1, 0.0]))),
    ];
    for (flag, o) in &cases {
        assert_eq!(refused_flag(Session::new(o, &gpu, &model)), *flag);
        let e = o.validate().unwrap_err().to_string();
        assert!(e.starts_with(flag) && e.contains("must"), "{e}");
    }
    // A good set of options gets as far as the missing capture.
    match Session::new(&with(&|_| {}), &gpu, &model) {
        Err(e) => assert!(e.to_string().contains("no-such-capture"), "{e}"),
        Ok(_) => panic!("a missing capture loaded"),
    }
}
