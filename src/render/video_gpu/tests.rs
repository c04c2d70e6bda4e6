//! The GPU video path against the CPU reference, `video::undistort(
//! video::linearise(..))`, on lavapipe.

use std::time::Duration;

use glam::{DVec2, DVec3};

use super::{remap_table, VideoPath, OUTSIDE};
use crate::camera::video::EyeImage;
use crate::geom::{CameraModel, Distortion};
use crate::hdr::Response;
use crate::render::gpu::Gpu;
use crate::render::video::{linearise, undistort};

fn gpu() -> Gpu {
    Gpu::headless().expect("a Vulkan adapter (lavapipe: mesa-vulkan-drivers)")
}

/// 320×240 with real barrel distortion (and a little tangential), or none.
fn camera(distorted: bool) -> CameraModel {
    let mut cam = CameraModel::ideal(320, 240, 250.0);
    if distorted {
        cam.distortion = Distortion::Pinhole5 {
            k: [-0.25, 0.08, 0.001, -0.0005, 0.0],
        };
    }
    cam
}

/// The sRGB transfer function's inverse, at `bits`.
fn srgb(bits: u8) -> Response {
    Response::from_inverse(bits, |y| {
        if y <= 0.04045 {
            y / 12.92
        } else {
            ((y + 0.055) / 1.055).powf(2.4)
        }
    })
}

/// Structure at every scale: a horizontal gradient (red), a vertical one
/// with a hard vertical edge (green), a 16-px checkerboard (blue) and a
/// saturated disc.
fn image(cam: &CameraModel, bits: u8) -> EyeImage {
    let (w, h) = (cam.width, cam.height);
    let top = ((1u32 << bits) - 1) as f64;
    let code = |v: f64| (v.clamp(0.0, 1.0) * top).round() as u16;
    let mut codes = Vec::with_capacity(3 * (w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (x as f64 / (w - 1) as f64, y as f64 / (h - 1) as f64);
            let disc = (x as f64 - 230.0).hypot(y as f64 - 80.0) < 30.0;
            let edge = if x < w / 3 { 0.1 } else { 0.8 };
            let check = if (x / 16 + y / 16) % 2 == 0 { 0.08 } else { 0.9 };
            if disc {
                codes.extend([code(1.0); 3]);
            } else {
                codes.extend([code(fx), code(0.5 * fy + edge * 0.5), code(check)]);
            }
        }
    }
    EyeImage {
        width: w,
        height: h,
        bit_depth: bits,
        codes,
    }
}

fn pixels(img: &EyeImage) -> Vec<[u16; 3]> {
    img.codes.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Pixels and channels where |gpu − cpu| exceeds one code's radiance step
/// at that pixel's code (the code of the frame pixel nearest the point it
/// shows: LUT[z+1] − LUT[z], over the exposure) plus f32 rounding (2e-6 of
/// the frame's brightest radiance, far below any code's step).
fn misses(cam: &CameraModel, r: &Response, img: &EyeImage, dt: f64, cpu: &[[f32; 3]], gpu: &[[f32; 3]]) -> usize {
    assert_eq!(cpu.len(), gpu.len());
    let n = r.codes();
    let mid = (n / 2) as f64;
    let x = |c: usize, z: usize| mid * r.exposure(c, z.min(n - 1) as u16) / dt;
    let step = |c: usize, z: usize| {
        if z + 1 < n {
            x(c, z + 1) - x(c, z)
        } else {
            x(c, z) - x(c, z - 1)
        }
    };
    let brightest = cpu.iter().flatten().fold(0.0f32, |m, v| m.max(*v)) as f64;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut bad = 0;
    for (k, (a, b)) in cpu.iter().zip(gpu).enumerate() {
        let q = DVec2::new((k % w) as f64, (k / w) as f64);
        let s = if crate::render::video::is_distorted(cam) {
            cam.project(DVec3::new((q.x - cam.cx) / cam.fx, (q.y - cam.cy) / cam.fy, 1.0))
        } else {
            Some(q)
        };
        let near = s.map_or(0, |s| {
            let (i, j) = (
                s.x.round().clamp(0.0, (w - 1) as f64),
                s.y.round().clamp(0.0, (h - 1) as f64),
            );
            j as usize * w + i as usize
        });
        for c in 0..3 {
            let z = img.codes[3 * near + c] as usize;
            let tol = step(c, z) + 2e-6 * brightest;
            let err = (a[c] as f64 - b[c] as f64).abs();
            if !(err <= tol) {
                bad += 1;
            }
        }
    }
    bad
}

/// The GPU and CPU frames of `img` at each exposure agree within a code.
fn agrees(distorted: bool, bits: u8) {
    let gpu = gpu();
    let cam = camera(distorted);
    let r = srgb(bits);
    let img = image(&cam, bits);
    let path = VideoPath::new(&gpu, &cam, &r).expect("a video path");
    for dt in [Duration::from_millis(10), Duration::from_millis(250)] {
        let s = dt.as_secs_f64();
        let cpu = undistort(&cam, &linearise(&pixels(&img), &r, s).expect("codes in range")).expect("sizes agree");
        let out = path.read_back(&gpu, &img, dt).expect("the GPU frame");
        assert_eq!(
            misses(&cam, &r, &img, s, &cpu, &out),
            0,
            "{bits}-bit, distorted {distorted}, {dt:?}"
        );
        assert!(out.iter().flatten().all(|v| v.is_finite() && *v >= 0.0));
        // Not trivially zero: the frame's mean within 1e-4 of the CPU's.
        let mean = |f: &[[f32; 3]]| f.iter().flatten().map(|v| *v as f64).sum::<f64>() / f.len() as f64;
        assert!((mean(&out) / mean(&cpu) - 1.0).abs() < 1e-4 && mean(&cpu) > 0.0);
    }
}

#[test]
fn the_gpu_video_matches_the_cpu_reference_through_real_distortion() {
    agrees(true, 8);
}

#[test]
fn the_gpu_video_matches_the_cpu_reference_without_distortion() {
    agrees(false, 8);
}

#[test]
fn the_gpu_video_matches_the_cpu_reference_at_10_bits() {
    agrees(true, 10);
}

#[test]
fn a_remap_off_by_half_a_pixel_fails_the_comparison() {
    let gpu = gpu();
    let r = srgb(8);
    let dt = Duration::from_millis(10);
    for distorted in [true, false] {
        let cam = camera(distorted);
        let img = image(&cam, 8);
        let cpu = undistort(&cam, &linearise(&pixels(&img), &r, 0.01).expect("codes in range")).expect("sizes agree");
        for shift in [DVec2::new(0.5, 0.0), DVec2::new(0.0, 0.5)] {
            let path = VideoPath::with_shift(&gpu, &cam, &r, shift).expect("a video path");
            let out = path.read_back(&gpu, &img, dt).expect("the GPU frame");
            let bad = misses(&cam, &r, &img, 0.01, &cpu, &out);
            // Every edge of the checkerboard, the green edge, the disc.
            assert!(bad > 1000, "shift {shift}, distorted {distorted}: only {bad} misses");
        }
    }
}

#[test]
fn the_remap_marks_what_shows_nothing_of_the_frame() {
    // Without distortion the remap is the identity, fractions zero.
    let cam = camera(false);
    let t = remap_table(&cam, DVec2::ZERO);
    assert_eq!(t[0], [0.0, 0.0, 0.0, 0.0]);
    assert_eq!(t[321], [1.0, 1.0, 0.0, 0.0]);
    assert_eq!(t.len(), 320 * 240);
    // Strong pincushion pushes the corners' points out of the frame.
    let mut pin = camera(false);
    pin.distortion = Distortion::Pinhole5 {
        k: [0.8, 0.0, 0.0, 0.0, 0.0],
    };
    let t = remap_table(&pin, DVec2::ZERO);
    assert_eq!(t[0], OUTSIDE);
    let centre = t[120 * 320 + 160];
    assert!(centre != OUTSIDE && (0.0..1.0).contains(&centre[2]));
    // The GPU shows black there, as the CPU reference does.
    let gpu = gpu();
    let r = srgb(8);
    let img = image(&pin, 8);
    let out = VideoPath::new(&gpu, &pin, &r)
        .expect("a video path")
        .read_back(&gpu, &img, Duration::from_millis(10))
        .expect("the GPU frame");
    let cpu = undistort(&pin, &linearise(&pixels(&img), &r, 0.01).expect("in range")).expect("sizes agree");
    assert_eq!(out[0], [0.0; 3]);
    assert_eq!(cpu[0], [0.0; 3]);
    assert_eq!(misses(&pin, &r, &img, 0.01, &cpu, &out), 0);
}

#[test]
fn the_renderer_shows_the_gpu_video_as_its_background() {
    let gpu = gpu();
    let cam = camera(true);
    let r = srgb(8);
    let img = image(&cam, 8);
    let dt = Duration::from_millis(20);
    let path = VideoPath::new(&gpu, &cam, &r).expect("a video path");
    let diffuse = crate::image::Image {
        width: 8,
        height: 4,
        pixels: vec![[1.0f32; 3]; 32],
    }
    .into();
    let mut ren = crate::render::shade::Renderer::new(&gpu, &cam, &diffuse).expect("a renderer");
    ren.set_background_video(&path, &img, dt).expect("the video");
    let frame = ren.render(&[]).expect("a frame");
    let want = path.read_back(&gpu, &img, dt).expect("the GPU frame");
    assert_eq!(frame.len(), want.len());
    for (f, w) in frame.iter().zip(&want) {
        assert_eq!([f[0], f[1], f[2]], *w);
        assert_eq!(f[3], 0.0, "the video is alpha 0");
    }
    // set_background still replaces it as before.
    let flat = vec![[0.25f32, 0.5, 1.0]; 320 * 240];
    ren.set_background(&flat).expect("a background");
    let frame = ren.render(&[]).expect("a frame");
    assert!(frame.iter().all(|p| *p == [0.25, 0.5, 1.0, 0.0]));
}

#[test]
fn video_errors_name_the_mismatch_and_the_fix() {
    let gpu = gpu();
    let cam = camera(true);
    let r = srgb(8);
    let path = VideoPath::new(&gpu, &cam, &r).expect("a video path");
    let img = image(&cam, 8);
    let dt = Duration::from_millis(10);
    let err = |img: &EyeImage, dt: Duration| match path.read_back(&gpu, img, dt) {
        Ok(_) => panic!("accepted a bad frame"),
        Err(e) => e.to_string(),
    };
    // Wrong size.
    let small = image(&CameraModel::ideal(319, 240, 250.0), 8);
    let e = err(&small, dt);
    assert!(
        e.contains("319×240") && e.contains("320×240") && e.contains("build the VideoPath"),
        "{e}"
    );
    // Codes that do not fill the frame.
    let mut short = img.clone();
    short.codes.pop();
    let e = err(&short, dt);
    assert!(e.contains("230399 codes") && e.contains("truncated"), "{e}");
    // Another bit depth than the response's.
    let e = err(&image(&cam, 10), dt);
    assert!(
        e.contains("10-bit") && e.contains("8-bit") && e.contains("recover the response"),
        "{e}"
    );
    // A code beyond the response.
    let mut over = img.clone();
    over.codes[1000] = 256;
    let e = err(&over, dt);
    assert!(e.contains("code 256") && e.contains("256 codes"), "{e}");
    // No exposure.
    let e = err(&img, Duration::ZERO);
    assert!(e.contains("exposure") && e.contains("positive"), "{e}");
    // A path for another camera than the renderer's.
    let diffuse = crate::image::Image {
        width: 8,
        height: 4,
        pixels: vec![[1.0f32; 3]; 32],
    }
    .into();
    let other = CameraModel::ideal(160, 120, 125.0);
    let mut ren = crate::render::shade::Renderer::new(&gpu, &other, &diffuse).expect("a renderer");
    let e = match ren.set_background_video(&path, &img, dt) {
        Ok(()) => panic!("accepted another camera's path"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("320×240") && e.contains("160×120"), "{e}");
    let mut shifted = camera(true);
    shifted.cx += 3.0;
    let mut ren = crate::render::shade::Renderer::new(&gpu, &shifted, &diffuse).expect("a renderer");
    assert!(ren.set_background_video(&path, &img, dt).is_err());
    // A response too short for its bit depth.
    let mut bad = srgb(8);
    bad.log_exposure[1].truncate(100);
    assert!(VideoPath::new(&gpu, &cam, &bad).is_err());
}

/// With shadows on, the renderer makes the GPU video inside the
/// differential-shadow pass; the frame equals the two-pass frame of the CPU
/// reference background (video, then `fs_shadowed`) to within a code, and
/// the shadow is really there. Then, shadows off, the video pass alone
/// refills the background that the one-pass frames never wrote.
#[test]
fn the_video_and_its_shadow_made_in_one_pass_match_the_two_pass_frame() {
    use std::f64::consts::{PI, TAU};

    use glam::DMat3;

    use crate::geom::Rigid;
    use crate::illum::lights::Light;
    use crate::render::mesh::Mesh;
    use crate::render::shade::video::VideoPass;
    use crate::render::shade::{Object, Renderer};
    use crate::render::shadow::Catcher;

    let gpu = gpu();
    let cam = camera(true);
    let r = srgb(8);
    let img = image(&cam, 8);
    let dt = Duration::from_millis(20);
    let path = VideoPath::new(&gpu, &cam, &r).expect("a video path");
    // The camera 1.44 m from the origin, looking down at the ground (y = 0).
    let eye = DVec3::new(0.0, 0.8, -1.2);
    let world_from_cam = Rigid::looking_along(-eye.normalize()).rotation;
    let cam_from_world = |p: DVec3| world_from_cam.transpose() * (p - eye);
    let sphere = Mesh::sphere(0.1, 24, 48);
    let obj = Object::new(
        &sphere,
        Rigid {
            rotation: world_from_cam.transpose(),
            translation: cam_from_world(DVec3::new(0.0, 0.1, 0.0)),
        },
        DMat3::IDENTITY,
    );
    let light = Light {
        direction: DVec3::new(1.0, 1.0, 0.0).normalize().to_array(),
        irradiance: [PI; 3],
        solid_angle: TAU * (1.0 - 0.03f64.cos()),
    };
    let catcher = Catcher::plane(cam_from_world(DVec3::ZERO), world_from_cam.transpose() * DVec3::Y);
    let diffuse = crate::image::Image {
        width: 8,
        height: 4,
        pixels: vec![[1.0f32; 3]; 32],
    }
    .into();
    let frame = |gpu_video: bool| {
        let mut ren = Renderer::new(&gpu, &cam, &diffuse).expect("a renderer");
        if gpu_video {
            ren.set_background_video(&path, &img, dt).expect("the video");
        } else {
            let cpu = undistort(
                &cam,
                &linearise(&pixels(&img), &r, dt.as_secs_f64()).expect("codes in range"),
            )
            .expect("sizes agree");
            ren.set_background(&cpu).expect("a background");
        }
        ren.set_shadows(std::slice::from_ref(&light), world_from_cam, Some(catcher))
            .expect("shadows");
        let out = ren.render(std::slice::from_ref(&obj)).expect("a frame");
        let pass = ren.last_video_pass;
        (ren, out, pass)
    };
    let (_, two, pass) = frame(false);
    assert_eq!(pass, None, "a CPU background has no GPU video pass");
    let (mut ren, one, pass) = frame(true);
    assert_eq!(pass, Some(VideoPass::WithShadows));
    let rgb = |f: &[[f32; 4]]| f.iter().map(|p| [p[0], p[1], p[2]]).collect::<Vec<_>>();
    assert_eq!(misses(&cam, &r, &img, dt.as_secs_f64(), &rgb(&two), &rgb(&one)), 0);
    // The same pixels are covered; and the catcher is darkened: more than
    // 200 video pixels below half the unshadowed video.
    assert!(one.iter().zip(&two).all(|(a, b)| a[3] == b[3]));
    let video = path.read_back(&gpu, &img, dt).expect("the GPU frame");
    let shadowed = one
        .iter()
        .zip(&video)
        .filter(|(o, v)| o[3] == 0.0 && v[1] > 0.01 && o[1] < 0.5 * v[1])
        .count();
    assert!(shadowed > 200, "{shadowed} shadowed pixels");
    // Shadows off: the video pass alone fills the background, once.
    ren.set_background_video(&path, &img, dt).expect("the video");
    ren.set_shadows(&[], DMat3::IDENTITY, None).expect("no shadows");
    let plain = ren.render(&[]).expect("a frame");
    assert_eq!(ren.last_video_pass, Some(VideoPass::Alone));
    assert!(plain.iter().zip(&video).all(|(p, v)| [p[0], p[1], p[2]] == *v));
    let again = ren.render(&[]).expect("a frame");
    assert_eq!(ren.last_video_pass, None, "no new frame, no video pass");
    assert_eq!(again, plain);
}
