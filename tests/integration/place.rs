//! Objects posed by the marker tracker: a detected marker's frame puts the
//! object where the marker really is.

use glam::{DMat3, DVec2, DVec3};
use lightprobe::camera::sim::views::{render_view, RayMap, RenderSettings};
use lightprobe::envmap::LatLongMap;
use lightprobe::geom::{CameraModel, Rigid};
use lightprobe::render::gpu::Gpu;
use lightprobe::render::mesh::Mesh;
use lightprobe::render::place::upright;
use lightprobe::render::shade::{Object, Renderer};
use lightprobe::track::{marker_texture, MarkerTracker};

#[test]
fn an_object_stands_on_the_detected_marker() {
    let cam = CameraModel::ideal(640, 480, 600.0);
    let side = 0.1;
    let tex = marker_texture("DICT_4X4_50", 3, side, 240).unwrap();
    // A marker on a table 0.5 m away, seen from above at an angle.
    let truth = Rigid {
        rotation: DMat3::from_rotation_x(130f64.to_radians()) * DMat3::from_rotation_z(0.4),
        translation: DVec3::new(0.03, 0.02, 0.5),
    };
    let img = render_view(&RayMap::new(&cam, 3), &tex, &truth, &RenderSettings::default(), 3, 0);
    let found = MarkerTracker::new(cam.clone(), "DICT_4X4_50", side)
        .unwrap()
        .detect(&img)
        .unwrap();
    let cam_from_marker = found
        .iter()
        .find(|m| m.id == 3)
        .expect("marker 3 detected")
        .cam_from_marker;
    // A 6 cm sphere standing on the marker (its z out of the marker is up).
    let sphere = Mesh::sphere(1.0, 32, 64);
    let size = 0.06;
    let (pose, world_from_object) = upright(&sphere, size, &cam_from_marker, DVec3::ZERO, DVec3::Z).unwrap();
    let r = size / (2.0 * 3f64.sqrt());
    let want = cam.project(truth.apply(DVec3::new(0.0, 0.0, r))).unwrap();
    let got = cam.project(pose.translation).unwrap();
    println!("sphere centre at {got:.2} px; on the true marker {want:.2} px");
    assert!((got - want).length() < 1.0, "{got} vs {want}");
    // Its base touches the marker's plane; +Y of the mesh is the marker's z.
    assert!((world_from_object * DVec3::Y - DVec3::Z).length() < 1e-12);
    // Rendered, its silhouette is centred there too.
    let gpu = Gpu::headless().expect("a Vulkan adapter (lavapipe)");
    let white = LatLongMap::new(8, 4, vec![[1.0; 3]; 32]);
    let mut rr = Renderer::new(&gpu, &cam, &white).unwrap();
    rr.set_background(&vec![[0.0; 3]; 640 * 480]).unwrap();
    let out = rr.render(&[Object::new(&sphere, pose, world_from_object)]).unwrap();
    let (mut c, mut n) = (DVec2::ZERO, 0.0);
    for (k, p) in out.iter().enumerate() {
        if p[3] == 1.0 {
            c += DVec2::new((k % 640) as f64, (k / 640) as f64);
            n += 1.0;
        }
    }
    assert!(n > 200.0);
    // A sphere's silhouette is centred on its centre's projection up to
    // perspective (a fraction of a pixel here).
    assert!((c / n - want).length() < 1.5, "{} vs {want}", c / n);
    // Bad input: no up, no size.
    assert!(upright(&sphere, size, &cam_from_marker, DVec3::ZERO, DVec3::ZERO).is_err());
    assert!(upright(&sphere, 0.0, &cam_from_marker, DVec3::ZERO, DVec3::Z).is_err());
}
