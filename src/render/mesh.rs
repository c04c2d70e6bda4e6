//! Meshes for the renderer: OBJ (`tobj`) and glTF 2.0 (`gltf`), flattened to
//! one indexed triangle list in the file's units, with normals computed where
//! the file has none, and the albedo (skin) texture's path when it names one.
//!
//! Missing normals are the area-weighted sum of the face normals around each
//! vertex (the cross product of two edges is twice the face's area along its
//! normal, so summing raw cross products weights by area; Max 1999 compares
//! the weightings). Every file is checked before the GPU sees it: indices in
//! range, finite positions, at least one triangle; a broken file is an
//! [`Error::BadInput`] naming the file and the fix, never a panic.

use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::error::Error;
use crate::image::Image;

/// An indexed triangle mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals (computed if the file has none).
    pub normals: Vec<[f32; 3]>,
    /// Texture coordinates, one per vertex, or empty.
    pub uvs: Vec<[f32; 2]>,
    /// Triangles, three indices each.
    pub indices: Vec<u32>,
    /// The albedo texture named by the file's material, resolved against the
    /// file's folder (OBJ `map_Kd`, with Windows `\` separators accepted).
    pub albedo_texture: Option<PathBuf>,
}

impl Mesh {
    /// Loads `.obj`, `.gltf` or `.glb`.
    pub fn load(path: &Path) -> Result<Mesh, Error> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        let mesh = match ext.as_deref() {
            Some("obj") => load_obj(path)?,
            Some("gltf") | Some("glb") => load_gltf(path)?,
            _ => return Err(Error::bad_input(path, "unknown mesh format: use .obj, .gltf or .glb")),
        };
        mesh.validate(path)?;
        Ok(mesh)
    }

    /// Builds a mesh from raw arrays, computing normals when `normals` is empty.
    pub fn from_parts(positions: Vec<[f32; 3]>, normals: Vec<[f32; 3]>, uvs: Vec<[f32; 2]>, indices: Vec<u32>) -> Mesh {
        let mut m = Mesh {
            normals: if normals.len() == positions.len() {
                normals
            } else {
                Vec::new()
            },
            positions,
            uvs,
            indices,
            albedo_texture: None,
        };
        if m.normals.is_empty() {
            m.normals = area_weighted_normals(&m.positions, &m.indices);
        }
        m
    }

    /// A UV sphere of `radius` with `rings` × `segments` quads (for tests
    /// and the preview's default object), with exact normals.
    pub fn sphere(radius: f32, rings: u32, segments: u32) -> Mesh {
        let (mut p, mut n, mut uv, mut idx) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for r in 0..=rings {
            let theta = std::f32::consts::PI * r as f32 / rings as f32;
            for s in 0..=segments {
                let phi = std::f32::consts::TAU * s as f32 / segments as f32;
                let d = [theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin()];
                p.push(d.map(|v| v * radius));
                n.push(d);
                uv.push([s as f32 / segments as f32, r as f32 / rings as f32]);
            }
        }
        let row = segments + 1;
        for r in 0..rings {
            for s in 0..segments {
                let (a, b) = (r * row + s, (r + 1) * row + s);
                // Counter-clockwise seen from outside.
                idx.extend_from_slice(&[a, a + 1, b, a + 1, b + 1, b]);
            }
        }
        Mesh::from_parts(p, n, uv, idx)
    }

    /// The axis-aligned bounds (min, max).
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.positions.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(Vec3::from(*p)), hi.max(Vec3::from(*p))),
        )
    }

    /// The eight corners of [`Mesh::bounds`]; corner k takes hi on axis
    /// i where bit i of k is set.
    pub fn corners(&self) -> [Vec3; 8] {
        let (lo, hi) = self.bounds();
        std::array::from_fn(|k| Vec3::select(glam::BVec3::new(k & 1 != 0, k & 2 != 0, k & 4 != 0), hi, lo))
    }

    fn validate(&self, path: &Path) -> Result<(), Error> {
        if self.indices.len() < 3 || !self.indices.len().is_multiple_of(3) {
            return Err(Error::bad_input(
                path,
                format!(
                    "{} indices: a mesh needs whole triangles (a multiple of 3, at least 3)",
                    self.indices.len()
                ),
            ));
        }
        let n = self.positions.len();
        if let Some(i) = self.indices.iter().find(|i| **i as usize >= n) {
            return Err(Error::bad_input(
                path,
                format!("index {i} is out of range: the mesh has {n} vertices (a corrupt or truncated file)"),
            ));
        }
        if let Some(k) = self.positions.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
            return Err(Error::bad_input(
                path,
                format!(
                    "vertex {k} has a non-finite position {:?}: re-export the mesh",
                    self.positions[k]
                ),
            ));
        }
        if !self.uvs.is_empty() && self.uvs.len() != n {
            return Err(Error::bad_input(path, "texture coordinates do not match the vertices"));
        }
        Ok(())
    }
}

/// Area-weighted vertex normals; a vertex on degenerate faces only gets +Y.
fn area_weighted_normals(p: &[[f32; 3]], idx: &[u32]) -> Vec<[f32; 3]> {
    let mut acc = vec![Vec3::ZERO; p.len()];
    for t in idx.chunks_exact(3) {
        let [a, b, c] = [t[0], t[1], t[2]].map(|i| i as usize);
        if a >= p.len() || b >= p.len() || c >= p.len() {
            continue; // reported by validate
        }
        let (pa, pb, pc) = (Vec3::from(p[a]), Vec3::from(p[b]), Vec3::from(p[c]));
        let n = (pb - pa).cross(pc - pa);
        for i in [a, b, c] {
            acc[i] += n;
        }
    }
    acc.into_iter()
        .map(|n| n.try_normalize().unwrap_or(Vec3::Y).to_array())
        .collect()
}

fn load_obj(path: &Path) -> Result<Mesh, Error> {
    let opts = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ..Default::default()
    };
    let text = std::fs::read(path).map_err(|e| Error::io("cannot read mesh", path, e))?;
    let text = lenient_numbers(&String::from_utf8_lossy(&text));
    let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let (models, materials) = tobj::load_obj_buf(&mut text.as_bytes(), &opts, |mtl| {
        let rel: PathBuf = mtl.to_string_lossy().replace('\\', "/").split('/').collect();
        tobj::load_mtl(dir.join(rel))
    })
    .map_err(|e| Error::bad_input(path, format!("not a readable OBJ: {e}")))?;
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut uvs = Vec::new();
    let mut indices = Vec::new();
    let mut all_normals = true;
    let mut all_uvs = true;
    let mut material = None;
    for m in &models {
        let mesh = &m.mesh;
        let base = positions.len() as u32;
        let count = mesh.positions.len() / 3;
        positions.extend(mesh.positions.chunks_exact(3).map(|v| [v[0], v[1], v[2]]));
        all_normals &= mesh.normals.len() == mesh.positions.len();
        all_uvs &= mesh.texcoords.len() / 2 == count;
        normals.extend(mesh.normals.chunks_exact(3).map(|v| [v[0], v[1], v[2]]));
        // OBJ's v runs up the image; textures are stored top row first.
        uvs.extend(mesh.texcoords.chunks_exact(2).map(|v| [v[0], 1.0 - v[1]]));
        indices.extend(mesh.indices.iter().map(|i| base + i));
        material = material.or(mesh.material_id);
    }
    // Missing materials are not fatal: the mesh renders with a flat albedo.
    let albedo_texture = match (material, materials) {
        (Some(id), Ok(mats)) => mats.get(id).and_then(|m| m.diffuse_texture.clone()).map(|t| {
            let rel: PathBuf = t
                .replace('\\', "/")
                .split('/')
                .filter(|s| !s.is_empty() && *s != ".")
                .collect();
            path.parent().unwrap_or(Path::new(".")).join(rel)
        }),
        _ => None,
    };
    let mut mesh = Mesh::from_parts(
        positions,
        if all_normals { normals } else { Vec::new() },
        if all_uvs { uvs } else { Vec::new() },
        indices,
    );
    mesh.albedo_texture = albedo_texture;
    Ok(mesh)
}

/// The OBJ with every number of a `v`, `vt` or `vn` line cut to its longest
/// valid prefix, as common readers (assimp's `fast_atof`) parse them:
/// `3.1+e2` reads as 3.1. Other lines pass unchanged.
fn lenient_numbers(text: &str) -> String {
    let prefix = |t: &str| -> String {
        (1..=t.len())
            .rev()
            .filter(|&n| t.is_char_boundary(n))
            .map(|n| &t[..n])
            .find(|p| p.parse::<f32>().is_ok())
            .unwrap_or("0")
            .to_string()
    };
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some(k @ ("v" | "vt" | "vn")) if words.clone().any(|w| w.parse::<f32>().is_err()) => {
                out.push_str(k);
                for w in words {
                    out.push(' ');
                    out.push_str(&prefix(w));
                }
            }
            _ => out.push_str(line),
        }
        out.push('\n');
    }
    out
}

/// glTF extension objects must be JSON objects (glTF 2.0 §3.12); the
/// `gltf` crate skips ones it does not know, even when malformed.
fn check_extensions(path: &Path, v: &serde_json::Value) -> Result<(), Error> {
    match v {
        serde_json::Value::Object(map) => {
            for (k, child) in map {
                if k == "extensions" {
                    let ok = child.as_object().is_some_and(|m| m.values().all(|e| e.is_object()));
                    if !ok {
                        return Err(Error::bad_input(
                            path,
                            format!("malformed \"extensions\" (each extension must be a JSON object): {child}"),
                        ));
                    }
                }
                check_extensions(path, child)?;
            }
            Ok(())
        }
        serde_json::Value::Array(a) => a.iter().try_for_each(|c| check_extensions(path, c)),
        _ => Ok(()),
    }
}

/// The JSON of a `.gltf`, or of a `.glb`'s first chunk.
fn gltf_json(path: &Path) -> Option<serde_json::Value> {
    let bytes = std::fs::read(path).ok()?;
    let json = if bytes.starts_with(b"glTF") {
        let len = u32::from_le_bytes(bytes.get(12..16)?.try_into().ok()?) as usize;
        bytes.get(20..20 + len)?.to_vec()
    } else {
        bytes
    };
    serde_json::from_slice(&json).ok()
}

fn load_gltf(path: &Path) -> Result<Mesh, Error> {
    if let Some(v) = gltf_json(path) {
        check_extensions(path, &v)?;
    }
    let (doc, buffers, _images) =
        gltf::import(path).map_err(|e| Error::bad_input(path, format!("not a loadable glTF 2.0 file: {e}")))?;
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut uvs = Vec::new();
    let mut indices = Vec::new();
    let (mut all_normals, mut all_uvs) = (true, true);
    let mut texture = None;
    for mesh in doc.meshes() {
        for prim in mesh.primitives() {
            if prim.mode() != gltf::mesh::Mode::Triangles {
                continue;
            }
            let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let Some(pos) = reader.read_positions() else {
                return Err(Error::bad_input(path, "a primitive has no POSITION attribute"));
            };
            let base = positions.len() as u32;
            let p: Vec<[f32; 3]> = pos.collect();
            let count = p.len();
            positions.extend(p);
            match reader.read_normals() {
                Some(n) => normals.extend(n),
                None => all_normals = false,
            }
            match reader.read_tex_coords(0) {
                Some(t) => uvs.extend(t.into_f32()),
                None => all_uvs = false,
            }
            match reader.read_indices() {
                Some(i) => indices.extend(i.into_u32().map(|i| base + i)),
                None => indices.extend(base..base + count as u32),
            }
            if texture.is_none() {
                texture = prim
                    .material()
                    .pbr_metallic_roughness()
                    .base_color_texture()
                    .and_then(|t| match t.texture().source().source() {
                        gltf::image::Source::Uri { uri, .. } => Some(uri.to_string()),
                        gltf::image::Source::View { .. } => None,
                    });
            }
        }
    }
    let mut mesh = Mesh::from_parts(
        positions,
        if all_normals { normals } else { Vec::new() },
        if all_uvs { uvs } else { Vec::new() },
        indices,
    );
    mesh.albedo_texture = texture.map(|u| path.parent().unwrap_or(Path::new(".")).join(u));
    Ok(mesh)
}

/// A linear-RGB texture (the skin / albedo map).
pub type Texture = Image<[f32; 3]>;

/// Loads an 8- or 16-bit PNG or JPEG albedo map, decoding sRGB to linear
/// (IEC 61966-2-1: c ≤ 0.04045 ? c/12.92 : ((c + 0.055)/1.055)^2.4).
pub fn load_albedo(path: &Path) -> Result<Texture, Error> {
    let img = image::open(path)
        .map_err(|e| Error::bad_input(path, format!("not a readable texture ({e}): use PNG or JPEG")))?
        .to_rgb32f();
    let lin = |c: f32| {
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    Ok(Image {
        width: img.width(),
        height: img.height(),
        pixels: img.pixels().map(|p| [lin(p[0]), lin(p[1]), lin(p[2])]).collect(),
    })
}
