//! The first of the paper's passes on wgpu: environment illumination,
//! diffuse, through the irradiance map (`diffuse.exr`, E(n)/π by normal —
//! whichever model the budget chose: SH, lights, or direct filtering),
//! composited over the camera frame in linear radiance, f32 throughout so a
//! sun cannot overflow. The shader is `shade.wgsl`.
//!
//! Projection: the calibrated pinhole (fx, fy, cx, cy; OpenCV's pixel
//! centres) in the vertex shader, so the silhouette lands where
//! `CameraModel::project` puts it; lens distortion is not applied to the
//! render yet (undistort the frame, or use a distortion-free model).

use glam::{DMat3, Mat4};
use wgpu::util::DeviceExt;

use super::gpu::{read_back, rigid_mat4, rot_mat4, tex_entry, texture_desc, upload, Gpu};
use super::mesh::{Image, Mesh};
use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::geom::{CameraModel, Rigid};

/// One object to draw.
pub struct Object<'a> {
    /// Its mesh (object frame).
    pub mesh: &'a Mesh,
    /// Object → camera.
    pub cam_from_object: Rigid,
    /// Object → probe (world) frame, rotation only: the diffuse map is
    /// indexed by world-frame normals.
    pub world_from_object: DMat3,
    /// Diffuse albedo.
    pub albedo: [f32; 3],
    /// Weight of the glossy map ([`Renderer::set_glossy`]); 0 = diffuse only.
    pub specular: f32,
    /// The skin (albedo) texture, multiplied into `albedo` by the mesh's
    /// texture coordinates (the paper's skin-texture pass).
    pub texture: Option<&'a Image>,
}

/// Depth range, metres.
const NEAR: f32 = 0.01;
const FAR: f32 = 100.0;

/// Renders `objects` over `background` (linear radiance, `camera`'s size) lit
/// by `diffuse`; returns RGBA per pixel, row-major: radiance, and alpha 1
/// where an object covers the pixel centre. One-shot: see [`Renderer`] for
/// a frame loop.
pub fn render_diffuse(
    gpu: &Gpu,
    camera: &CameraModel,
    background: &[[f32; 3]],
    objects: &[Object],
    diffuse: &LatLongMap,
) -> Result<Vec<[f32; 4]>, Error> {
    let mut r = Renderer::new(gpu, camera, diffuse)?;
    r.set_background(background)?;
    r.render(objects)
}

/// The diffuse pass, built once: pipelines, targets and textures persist
/// across frames; the background and the illumination can be replaced
/// between frames (the hot swap of a new capture), and meshes are uploaded
/// once per distinct mesh.
pub struct Renderer<'g> {
    gpu: &'g Gpu,
    camera: CameraModel,
    layout: wgpu::BindGroupLayout,
    bg_pipe: wgpu::RenderPipeline,
    mesh_pipe: wgpu::RenderPipeline,
    target: wgpu::Texture,
    depth: wgpu::TextureView,
    diffuse: wgpu::Texture,
    glossy: wgpu::Texture,
    background: wgpu::Texture,
    meshes: Vec<(usize, usize, wgpu::Buffer, wgpu::Buffer)>,
    /// Skin textures by address; the 1×1 white stands in for none.
    textures: Vec<(usize, wgpu::Texture)>,
    white: wgpu::Texture,
    jitter: [f32; 2],
}

/// The radical inverse of `i` in `base` (the Halton sequence), in [0, 1).
fn halton(mut i: u32, base: u32) -> f64 {
    let (mut f, mut r) = (1.0, 0.0);
    while i > 0 {
        f /= base as f64;
        r += f * (i % base) as f64;
        i /= base;
    }
    r
}

impl<'g> Renderer<'g> {
    /// The pass for `camera`'s image size, lit by `diffuse`.
    pub fn new(gpu: &'g Gpu, camera: &CameraModel, diffuse: &LatLongMap) -> Result<Self, Error> {
        let (w, h) = (camera.width, camera.height);
        if w == 0 || h == 0 || w > 8192 || h > 8192 {
            return Err(Error::bad_input(
                "<render>",
                format!("{w}×{h} is not a renderable size"),
            ));
        }
        let d = &gpu.device;
        let module = d.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("shade"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shade.wgsl").into()),
        });
        let target = d.create_texture(&texture_desc(
            "radiance",
            w,
            h,
            wgpu::TextureFormat::Rgba32Float,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        ));
        let depth = d
            .create_texture(&texture_desc(
                "depth",
                w,
                h,
                wgpu::TextureFormat::Depth32Float,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            ))
            .create_view(&Default::default());
        let layout = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("shade"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                tex_entry(1),
                tex_entry(2),
                tex_entry(3),
                tex_entry(4),
            ],
        });
        let pl = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("shade"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = |vs: &str, fs: &str, buffers: &[Option<wgpu::VertexBufferLayout>], depth_test: bool| {
            d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(vs),
                layout: Some(&pl),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some(vs),
                    compilation_options: Default::default(),
                    buffers,
                },
                primitive: wgpu::PrimitiveState {
                    cull_mode: None,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: wgpu::TextureFormat::Depth32Float,
                    depth_write_enabled: Some(depth_test),
                    depth_compare: Some(if depth_test {
                        wgpu::CompareFunction::Less
                    } else {
                        wgpu::CompareFunction::Always
                    }),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some(fs),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::TextureFormat::Rgba32Float.into())],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let vertex_layout = wgpu::VertexBufferLayout {
            array_stride: 32,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2],
        };
        let sampled = wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST;
        let mut r = Renderer {
            gpu,
            camera: camera.clone(),
            bg_pipe: pipeline("vs_bg", "fs_bg", &[], false),
            mesh_pipe: pipeline("vs_mesh", "fs_mesh", &[Some(vertex_layout)], true),
            layout,
            target,
            depth,
            diffuse: d.create_texture(&texture_desc(
                "diffuse",
                diffuse.width,
                diffuse.height,
                wgpu::TextureFormat::Rgba32Float,
                sampled,
            )),
            glossy: d.create_texture(&texture_desc("glossy", 1, 1, wgpu::TextureFormat::Rgba32Float, sampled)),
            background: d.create_texture(&texture_desc(
                "background",
                w,
                h,
                wgpu::TextureFormat::Rgba32Float,
                sampled,
            )),
            meshes: Vec::new(),
            textures: Vec::new(),
            white: d.create_texture(&texture_desc("white", 1, 1, wgpu::TextureFormat::Rgba32Float, sampled)),
            jitter: [0.0; 2],
        };
        r.set_diffuse(diffuse)?;
        upload(gpu, &r.glossy, &[[0.0; 3]]);
        upload(gpu, &r.white, &[[1.0; 3]]);
        Ok(r)
    }

    /// Replaces the illumination (a new capture): the next frame uses it.
    pub fn set_diffuse(&mut self, diffuse: &LatLongMap) -> Result<(), Error> {
        refill(self.gpu, &mut self.diffuse, "diffuse", diffuse)
    }

    /// Sets the glossy map (`glossy_s<EXP>.exr`: radiance prefiltered with a
    /// normalised Phong lobe, by reflection direction) that objects with a
    /// `specular` weight reflect.
    pub fn set_glossy(&mut self, glossy: &LatLongMap) -> Result<(), Error> {
        refill(self.gpu, &mut self.glossy, "glossy", glossy)
    }

    /// Replaces the video frame (linear radiance, the camera's size).
    pub fn set_background(&mut self, background: &[[f32; 3]]) -> Result<(), Error> {
        let (w, h) = (self.camera.width, self.camera.height);
        if background.len() != (w * h) as usize {
            return Err(Error::bad_input(
                "<render>",
                format!("the background has {} pixels, the camera {w}×{h}", background.len()),
            ));
        }
        upload(self.gpu, &self.background, background);
        Ok(())
    }

    /// Draws one frame and reads it back (see [`render_diffuse`]).
    pub fn render(&mut self, objects: &[Object]) -> Result<Vec<[f32; 4]>, Error> {
        self.render_jittered(objects, [0.0; 2])
    }

    /// The paper's accumulation-buffer antialiasing: the mean of `samples`
    /// frames whose geometry is shifted by sub-pixel offsets from the
    /// (2, 3) Halton sequence, centred on the pixel (the video is not
    /// resampled). Alpha becomes the covered fraction. The error against
    /// the area-averaged image falls roughly as 1/N along edges.
    pub fn render_accumulated(&mut self, objects: &[Object], samples: u32) -> Result<Vec<[f32; 4]>, Error> {
        if samples <= 1 {
            return self.render(objects);
        }
        let mut acc: Vec<[f32; 4]> = Vec::new();
        for k in 0..samples {
            let j = [halton(k + 1, 2) as f32 - 0.5, halton(k + 1, 3) as f32 - 0.5];
            let img = self.render_jittered(objects, j)?;
            if acc.is_empty() {
                acc = img;
            } else {
                for (a, p) in acc.iter_mut().zip(&img) {
                    for c in 0..4 {
                        a[c] += p[c];
                    }
                }
            }
        }
        let n = samples as f32;
        acc.iter_mut().for_each(|p| p.iter_mut().for_each(|v| *v /= n));
        Ok(acc)
    }

    fn render_jittered(&mut self, objects: &[Object], jitter: [f32; 2]) -> Result<Vec<[f32; 4]>, Error> {
        self.jitter = jitter;
        let d = &self.gpu.device;
        for o in objects {
            // Meshes are keyed by address and size: the same mesh, drawn
            // frame after frame, is uploaded once.
            let key = (o.mesh as *const Mesh as usize, o.mesh.indices.len());
            if !self.meshes.iter().any(|m| (m.0, m.1) == key) {
                let verts: Vec<u8> = o
                    .mesh
                    .positions
                    .iter()
                    .zip(&o.mesh.normals)
                    .enumerate()
                    .flat_map(|(k, (p, n))| {
                        let t = o.mesh.uvs.get(k).copied().unwrap_or([0.0; 2]);
                        [p[0], p[1], p[2], n[0], n[1], n[2], t[0], t[1]]
                    })
                    .flat_map(f32::to_le_bytes)
                    .collect();
                let vb = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("vertices"),
                    contents: &verts,
                    usage: wgpu::BufferUsages::VERTEX,
                });
                let ib = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("indices"),
                    contents: &o.mesh.indices.iter().flat_map(|i| i.to_le_bytes()).collect::<Vec<u8>>(),
                    usage: wgpu::BufferUsages::INDEX,
                });
                self.meshes.push((key.0, key.1, vb, ib));
            }
        }
        let diffuse_view = self.diffuse.create_view(&Default::default());
        let bg_view = self.background.create_view(&Default::default());
        let glossy_view = self.glossy.create_view(&Default::default());
        for o in objects {
            if let Some(t) = o.texture {
                let key = t as *const Image as usize;
                if !self.textures.iter().any(|e| e.0 == key) {
                    let tex = d.create_texture(&texture_desc(
                        "skin",
                        t.width.max(1),
                        t.height.max(1),
                        wgpu::TextureFormat::Rgba32Float,
                        wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                    ));
                    if t.rgb.len() == (t.width * t.height) as usize && !t.rgb.is_empty() {
                        upload(self.gpu, &tex, &t.rgb);
                    } else {
                        return Err(Error::bad_input("<render>", "a skin texture's size and data disagree"));
                    }
                    self.textures.push((key, tex));
                }
            }
        }
        let skin_view = |o: Option<&Object>| {
            let t = o
                .and_then(|o| o.texture)
                .and_then(|t| self.textures.iter().find(|e| e.0 == t as *const Image as usize))
                .map_or(&self.white, |e| &e.1);
            t.create_view(&Default::default())
        };
        let bind = |uniform: &wgpu::Buffer, skin: &wgpu::TextureView| {
            d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &self.layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: uniform.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: wgpu::BindingResource::TextureView(&diffuse_view),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: wgpu::BindingResource::TextureView(&bg_view),
                    },
                    wgpu::BindGroupEntry {
                        binding: 3,
                        resource: wgpu::BindingResource::TextureView(&glossy_view),
                    },
                    wgpu::BindGroupEntry {
                        binding: 4,
                        resource: wgpu::BindingResource::TextureView(skin),
                    },
                ],
            })
        };
        let bg_bind = bind(&self.uniforms(None), &skin_view(None));
        let drawn: Vec<(wgpu::BindGroup, usize, u32)> = objects
            .iter()
            .map(|o| {
                let key = (o.mesh as *const Mesh as usize, o.mesh.indices.len());
                let slot = self.meshes.iter().position(|m| (m.0, m.1) == key).unwrap_or(0);
                (
                    bind(&self.uniforms(Some(o)), &skin_view(Some(o))),
                    slot,
                    o.mesh.indices.len() as u32,
                )
            })
            .collect();
        let view = self.target.create_view(&Default::default());
        let mut enc = d.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("environment illumination"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.depth,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            pass.set_pipeline(&self.bg_pipe);
            pass.set_bind_group(0, &bg_bind, &[]);
            pass.draw(0..3, 0..1);
            pass.set_pipeline(&self.mesh_pipe);
            for (bg, slot, n) in &drawn {
                let (_, _, vb, ib) = &self.meshes[*slot];
                pass.set_bind_group(0, bg, &[]);
                pass.set_vertex_buffer(0, vb.slice(..));
                pass.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..*n, 0, 0..1);
            }
        }
        read_back(self.gpu, enc, &self.target)
    }

    fn uniforms(&self, o: Option<&Object>) -> wgpu::Buffer {
        let c = &self.camera;
        let mut u: Vec<f32> = Vec::with_capacity(48);
        let (cam, world) = match o {
            Some(o) => (rigid_mat4(&o.cam_from_object), rot_mat4(&o.world_from_object)),
            None => (Mat4::IDENTITY, Mat4::IDENTITY),
        };
        u.extend(cam.to_cols_array());
        u.extend(world.to_cols_array());
        u.extend([c.fx as f32, c.fy as f32, c.cx as f32, c.cy as f32]);
        u.extend([c.width as f32, c.height as f32, NEAR, FAR]);
        let a = o.map_or([1.0; 3], |o| o.albedo);
        u.extend([a[0], a[1], a[2], 1.0]);
        u.extend([self.jitter[0], self.jitter[1], 0.0, 0.0]);
        // world_from_cam = world_from_obj · (cam_from_obj)⁻¹, rotation only.
        let wfc = match o {
            Some(o) => rot_mat4(&(o.world_from_object * o.cam_from_object.rotation.inverse())),
            None => Mat4::IDENTITY,
        };
        u.extend(wfc.to_cols_array());
        u.extend([o.map_or(0.0, |o| o.specular), 0.0, 0.0, 0.0]);
        self.gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("uniforms"),
            contents: &u.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>(),
            usage: wgpu::BufferUsages::UNIFORM,
        })
    }
}

/// Uploads a lat-long map into `tex`, replacing the texture when the size
/// changes (a new capture may have another resolution).
fn refill(gpu: &Gpu, tex: &mut wgpu::Texture, label: &str, map: &LatLongMap) -> Result<(), Error> {
    if map.data.len() != (map.width * map.height) as usize || map.width == 0 {
        return Err(Error::bad_input(
            "<render>",
            format!("the {label} map's size and data disagree"),
        ));
    }
    if (tex.width(), tex.height()) != (map.width, map.height) {
        *tex = gpu.device.create_texture(&texture_desc(
            label,
            map.width,
            map.height,
            wgpu::TextureFormat::Rgba32Float,
            wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        ));
    }
    upload(gpu, tex, &map.data);
    Ok(())
}
