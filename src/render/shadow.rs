//! Soft shadows from the dominant lights (`lights.json`) on a shadow-catcher
//! plane, by differential rendering (Debevec 1998; the paper's soft
//! shadows): the video is darkened by the ratio of shadowed to unshadowed
//! irradiance at the plane,
//!
//!   ratio = 1 − Σ_k E_k max(0, n·ω_k) (1 − V_k) / (π D(n)),
//!
//! per channel, where E_k is light k's irradiance (Σ L·dω), ω_k its
//! direction, V_k ∈ [0, 1] the fraction of it that the objects leave
//! visible, and π D(n) the plane's whole irradiance from the diffuse map
//! (D = E/π by normal, lights included). The object's occlusion of the rest
//! of the sky is not modelled.
//!
//! V_k comes from an orthographic shadow map along ω_k (MAP_SIZE², fitted
//! to the objects' bounding boxes), filtered as PCSS (Fernando 2005): a
//! blocker search gives the mean blocker depth d_b; a light that subtends a
//! disc of angular radius α (solid angle Ω = 2π(1 − cos α)) seen past an
//! occluder at distance d_r − d_b above the receiver is cut by it over a disc
//! of radius (d_r − d_b)·tan α in the occluder's plane (similar triangles),
//! so the PCF kernel is that disc and V is its unoccluded fraction — exact
//! for a planar occluder parallel to the map, and the penumbra on the plane
//! is 2 (d_r − d_b) tan α wide. The ratio is computed once per frame
//! (`fs_ratio` in `shade.wgsl`) and multiplies the video under every
//! accumulation sample.

use glam::{DMat3, DVec3, Mat4, Vec3, Vec4};

use super::cache::Cache;
use super::gpu::{bind, buffer_entry, layouts, shader, texture_desc, uniform, Gpu};
use crate::error::Error;
use crate::illum::lights::Light;

/// Lights that cast shadows, at most (the strongest are kept).
pub const MAX_LIGHTS: usize = 4;
/// Shadow-map side, texels.
pub const MAP_SIZE: u32 = 1024;

/// The real surface under the objects that receives their shadows, in the
/// camera frame: a disc of the plane through `point` with normal `normal`.
#[derive(Clone, Copy, Debug)]
pub struct Catcher {
    /// A point of the plane (the disc's centre), camera frame, metres.
    pub point: DVec3,
    /// Unit normal, camera frame, on the objects' side.
    pub normal: DVec3,
    /// The disc's radius, metres (`f64::INFINITY`: the whole plane).
    pub radius: f64,
    /// Pixels that are not the ground although the plane passes behind
    /// them — a circle (cx, cy, r), e.g. the probe ball in a capture's frame.
    pub mask: Option<[f64; 3]>,
}

impl Catcher {
    /// The whole plane through `point` with normal `normal`, nothing masked.
    pub fn plane(point: DVec3, normal: DVec3) -> Catcher {
        Catcher {
            point,
            normal,
            radius: f64::INFINITY,
            mask: None,
        }
    }
}

/// One object as the shadow pass needs it.
pub(crate) struct Caster {
    pub slot: usize,
    pub cam_from_object: Mat4,
    /// Its bounding box's corners, camera frame.
    pub corners: [Vec3; 8],
}

impl Caster {
    /// `mesh` (uploaded in `slot`) at `cam_from_object`.
    pub fn of(slot: usize, mesh: &super::mesh::Mesh, cam_from_object: Mat4) -> Caster {
        let corners = mesh.corners().map(|p| cam_from_object.transform_point3(p));
        Caster {
            slot,
            cam_from_object,
            corners,
        }
    }
}

/// The shadow maps and what the shading pass needs to read them.
pub(crate) struct Shadows {
    pipe: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    maps: wgpu::Texture,
    /// Camera-frame lights: direction, irradiance, tan α.
    lights: Vec<(Vec3, [f32; 3], f32)>,
    catcher: Option<Catcher>,
    world_from_cam: DMat3,
}

/// Floats in the shading pass's `Shadows` uniform (shade.wgsl).
pub(crate) const UNIFORM_FLOATS: usize = 16 + 4 + 4 + 4 + MAX_LIGHTS * 28;

impl Shadows {
    pub fn new(gpu: &Gpu) -> Shadows {
        let d = &gpu.device;
        let module = shader(gpu, "shadow", include_str!("shadow.wgsl"));
        let (layout, pl) = layouts(
            gpu,
            "shadow",
            &[buffer_entry(
                0,
                wgpu::ShaderStages::VERTEX,
                wgpu::BufferBindingType::Uniform,
            )],
        );
        let positions = wgpu::VertexBufferLayout {
            array_stride: 32,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3],
        };
        let pipe = d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("shadow"),
            layout: Some(&pl),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_shadow"),
                compilation_options: Default::default(),
                buffers: &[Some(positions)],
            },
            primitive: Default::default(),
            depth_stencil: Some(wgpu::DepthStencilState {
                format: wgpu::TextureFormat::Depth32Float,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: None,
            multiview_mask: None,
            cache: None,
        });
        let mut desc = texture_desc(
            "shadow maps",
            MAP_SIZE,
            MAP_SIZE,
            wgpu::TextureFormat::Depth32Float,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
        );
        desc.size.depth_or_array_layers = MAX_LIGHTS as u32;
        Shadows {
            pipe,
            layout,
            maps: d.create_texture(&desc),
            lights: Vec::new(),
            catcher: None,
            world_from_cam: DMat3::IDENTITY,
        }
    }

    /// Sets the shadowing lights (world frame, as `lights.json`), the
    /// camera's orientation in the world, and the catcher; no catcher or no
    /// lights turns the pass off. The strongest [`MAX_LIGHTS`] are kept.
    pub fn set(&mut self, lights: &[Light], world_from_cam: DMat3, catcher: Option<Catcher>) -> Result<(), Error> {
        for l in lights {
            l.validate()?;
        }
        if let Some(c) = &catcher {
            let mask_ok = c.mask.is_none_or(|m| m.iter().all(|v| v.is_finite()));
            if !(c.point.is_finite()
                && c.normal.is_finite()
                && (c.normal.length() - 1.0).abs() < 1e-3
                && c.radius > 0.0
                && mask_ok)
            {
                return Err(Error::invalid(
                    "the render",
                    "the shadow catcher needs a finite point, a unit normal, a positive radius and a finite mask",
                ));
            }
        }
        let mut sorted: Vec<&Light> = lights.iter().collect();
        let power = |l: &Light| l.irradiance.iter().sum::<f64>();
        sorted.sort_by(|a, b| power(b).total_cmp(&power(a)));
        if sorted.len() > MAX_LIGHTS {
            tracing::info!("{} lights: the {MAX_LIGHTS} strongest cast shadows", sorted.len());
        }
        let cam_from_world = world_from_cam.transpose();
        self.lights = sorted
            .iter()
            .take(MAX_LIGHTS)
            .map(|l| {
                let dir = (cam_from_world * DVec3::from_array(l.direction)).normalize().as_vec3();
                // Ω = 2π(1 − cos α).
                let cos_a = (1.0 - l.solid_angle / std::f64::consts::TAU).clamp(-1.0, 1.0);
                let tan_a = (1.0 - cos_a * cos_a).sqrt() / cos_a.max(1e-3);
                (dir, l.irradiance.map(|v| v as f32), tan_a as f32)
            })
            .collect();
        self.catcher = catcher;
        self.world_from_cam = world_from_cam;
        Ok(())
    }

    /// New lights for the same catcher and camera (a new capture).
    pub fn replace_lights(&mut self, lights: &[Light]) -> Result<(), Error> {
        if self.catcher.is_none() {
            return Ok(());
        }
        self.set(lights, self.world_from_cam, self.catcher)
    }

    /// Whether the pass runs.
    pub fn active(&self) -> bool {
        self.catcher.is_some() && !self.lights.is_empty()
    }

    /// The maps, as the shading pass binds them.
    pub fn view(&self) -> wgpu::TextureView {
        self.maps.create_view(&wgpu::TextureViewDescriptor {
            dimension: Some(wgpu::TextureViewDimension::D2Array),
            ..Default::default()
        })
    }

    /// Records the depth passes of `casters` for every light into `enc` and
    /// returns the ratio pass's uniform (zeros when off).
    pub fn encode(&self, gpu: &Gpu, enc: &mut wgpu::CommandEncoder, cache: &Cache, casters: &[Caster]) -> Vec<f32> {
        let mut u = vec![0.0f32; UNIFORM_FLOATS];
        let Some(catcher) = self.catcher.filter(|_| self.active() && !casters.is_empty()) else {
            return u;
        };
        let w = super::gpu::rot_mat4(&self.world_from_cam);
        u[..16].copy_from_slice(&w.to_cols_array());
        let n = catcher.normal.as_vec3();
        u[16..20].copy_from_slice(&[n.x, n.y, n.z, catcher.normal.dot(catcher.point) as f32]);
        u[20] = self.lights.len() as f32;
        if let Some(m) = catcher.mask {
            u[21..24].copy_from_slice(&m.map(|v| v as f32));
        }
        let p = catcher.point.as_vec3();
        u[24..28].copy_from_slice(&[p.x, p.y, p.z, catcher.radius.min(f32::MAX as f64) as f32]);
        let corners: Vec<Vec3> = casters.iter().flat_map(|c| c.corners).collect();
        for (k, (dir, e, tan_a)) in self.lights.iter().enumerate() {
            let (clip_from_cam, params) = fit(*dir, *tan_a, &corners);
            let at = 28 + k * 28;
            u[at..at + 16].copy_from_slice(&clip_from_cam.to_cols_array());
            u[at + 16..at + 20].copy_from_slice(&[dir.x, dir.y, dir.z, 0.0]);
            u[at + 20..at + 24].copy_from_slice(&[e[0], e[1], e[2], 0.0]);
            u[at + 24..at + 28].copy_from_slice(&params);
            let view = self.maps.create_view(&wgpu::TextureViewDescriptor {
                dimension: Some(wgpu::TextureViewDimension::D2),
                base_array_layer: k as u32,
                array_layer_count: Some(1),
                ..Default::default()
            });
            let binds: Vec<wgpu::BindGroup> = casters
                .iter()
                .map(|c| {
                    let m = uniform(gpu, &(clip_from_cam * c.cam_from_object).to_cols_array());
                    bind(gpu, &self.layout, &[(0, m.as_entire_binding())])
                })
                .collect();
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("shadow map"),
                color_attachments: &[],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            pass.set_pipeline(&self.pipe);
            for (c, b) in casters.iter().zip(&binds) {
                let m = cache.get(c.slot);
                pass.set_bind_group(0, b, &[]);
                pass.set_vertex_buffer(0, m.vertices.slice(..));
                pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..m.count, 0, 0..1);
            }
        }
        u
    }
}

/// The orthographic clip-from-camera matrix along a light towards `dir`
/// that holds `corners` (widened by the largest penumbra), and the shading
/// parameters (tan α, metres per texel, depth range in metres, bias).
///
/// Light space: basis (s, t) across the light, depth d = −X·dir (growing
/// away from the light); clip x, y = (X·s − c·s)/e, (X·t − c·t)/e, clip z =
/// (d − d₀)/range. The range reaches 4e past the farthest corner, enough for
/// a receiver under the objects; deeper receivers compare correctly anyway
/// (their depth is computed, not stored).
fn fit(dir: Vec3, tan_a: f32, corners: &[Vec3]) -> (Mat4, [f32; 4]) {
    let a = if dir.y.abs() < 0.9 { Vec3::Y } else { Vec3::X };
    let s = a.cross(dir).normalize();
    let t = dir.cross(s);
    let n = corners.len().max(1) as f32;
    let c = corners.iter().copied().sum::<Vec3>() / n;
    let mut e = 1e-4f32;
    let (mut d0, mut d1) = (f32::INFINITY, f32::NEG_INFINITY);
    for p in corners {
        let q = *p - c;
        e = e.max(q.dot(s).abs()).max(q.dot(t).abs());
        d0 = d0.min(-p.dot(dir));
        d1 = d1.max(-p.dot(dir));
    }
    let range = (d1 - d0) + 4.0 * e + 1e-3;
    // The penumbra can spill (range · tan α) beyond the objects' outline.
    let e = e + range * tan_a.min(1.0) + 1e-3;
    let d0 = d0 - 1e-3;
    let row = |v: Vec3, w: f32| Vec4::new(v.x, v.y, v.z, w);
    let m = Mat4::from_cols(
        row(s / e, -c.dot(s) / e),
        row(t / e, -c.dot(t) / e),
        row(-dir / range, -d0 / range),
        Vec4::W,
    )
    .transpose();
    let texel = 2.0 * e / MAP_SIZE as f32;
    (m, [tan_a, texel, range, 1.5 * texel + 1e-4 * range])
}
