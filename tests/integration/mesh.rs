//! Mesh loading on the shared meshes: valid, edge-case and broken files.

use lightprobe::render::mesh::Mesh;

use crate::common::test_data;

#[test]
fn the_shared_meshes_load_with_normals_and_textures() {
    let bunny = Mesh::load(&test_data("valid/meshes/bunny.obj")).unwrap();
    assert_eq!(bunny.indices.len() / 3, 69_666);
    assert_eq!(bunny.normals.len(), bunny.positions.len());
    assert!(bunny
        .normals
        .iter()
        .all(|n| (glam::Vec3::from(*n).length() - 1.0).abs() < 1e-4));
    let boxed = Mesh::load(&test_data("valid/meshes/BoxTextured/BoxTextured.gltf")).unwrap();
    assert_eq!(boxed.indices.len(), 36);
    assert!(
        boxed.albedo_texture.as_ref().is_some_and(|t| t.exists()),
        "{:?}",
        boxed.albedo_texture
    );
    // Windows separators in map_Kd are accepted.
    let dir = test_data("valid/meshes/spider");
    let obj = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj")))
        .unwrap();
    let spider = Mesh::load(&obj).unwrap();
    assert!(spider.indices.len() > 300);
    let tex = spider.albedo_texture.clone().expect("the spider names a texture");
    assert!(tex.exists(), "{tex:?}");
    for edge in ["box_longline.obj", "number_formats.obj"] {
        let m = Mesh::load(&test_data(&format!("valid/meshes/edge/{edge}"))).unwrap();
        assert!(!m.indices.is_empty(), "{edge}");
    }
}

#[test]
fn broken_meshes_are_clear_errors() {
    let root = test_data("invalid/meshes");
    let mut files = Vec::new();
    for d in std::fs::read_dir(&root).unwrap() {
        for f in std::fs::read_dir(d.unwrap().path()).unwrap() {
            let p = f.unwrap().path();
            if p.extension().is_some_and(|e| e == "gltf" || e == "glb") {
                files.push(p);
            }
        }
    }
    assert!(files.len() >= 10, "{files:?}");
    for p in files {
        let e = Mesh::load(&p).expect_err(&format!("{} must be rejected", p.display()));
        let text = e.to_string();
        assert!(text.contains(p.file_name().unwrap().to_str().unwrap()), "{text}");
        println!("{}: {text}", p.display());
    }
    let e = Mesh::load(std::path::Path::new("model.stl")).unwrap_err();
    assert!(e.to_string().contains(".obj, .gltf or .glb"), "{e}");
}

#[test]
fn computed_normals_match_a_spheres_exact_ones() {
    let exact = Mesh::sphere(1.0, 24, 48);
    let computed = Mesh::from_parts(exact.positions.clone(), vec![], vec![], exact.indices.clone());
    // Away from the poles and the seam (split vertices see half their faces).
    let worst = exact
        .normals
        .iter()
        .zip(&computed.normals)
        .zip(&exact.positions)
        .filter(|(_, p)| p[1].abs() < 0.95 && !(p[2].abs() < 1e-6 && p[0] > 0.0))
        .map(|((a, b), _)| glam::Vec3::from(*a).angle_between(glam::Vec3::from(*b)).to_degrees())
        .fold(0.0, f32::max);
    assert!(worst < 1.0, "worst normal error {worst}°");
}
