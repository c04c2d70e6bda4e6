//! Stereo output for the HMD: each eye rendered with its own camera
//! (`hmd.rs`), then both pre-distorted through the lens's distortion mesh
//! into one side-by-side frame (left eye on the left), read back once.
//!
//! The mesh has GRID_X × GRID_Y quads per eye; the pre-distortion is exact
//! at the vertices and linear between them (at 1280×720 with the built-in
//! lens, 0.16 px at worst from the exact mapping where the image shows:
//! tested; 10-pixel cells — 32-pixel ones were 2.9 px off at the edges).

use glam::DVec2;
use wgpu::util::DeviceExt;

use super::gpu::{bind, buffer_entry, colour_pass, layouts, read_back, shader, texture_desc, uniform, Gpu};
use super::hmd::{Eye, HmdProfile};
use super::pipes::TARGET;
use super::shade::{Object, Renderer};
use super::shadow::Catcher;
use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::geom::Rigid;
use crate::illum::lights::Light;

/// Quads per eye across.
pub const GRID_X: u32 = 128;
/// Quads per eye down.
pub const GRID_Y: u32 = 72;

/// Both eyes and the distortion pass.
pub struct Stereo<'g> {
    gpu: &'g Gpu,
    /// The profile.
    pub profile: HmdProfile,
    left: Renderer<'g>,
    right: Renderer<'g>,
    pipe: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    /// Per eye: vertices (display x, y; source x, y) and indices.
    meshes: [(wgpu::Buffer, wgpu::Buffer); 2],
    out: wgpu::Texture,
}

const EYES: [Eye; 2] = [Eye::Left, Eye::Right];

impl<'g> Stereo<'g> {
    /// Both eyes' passes, lit by `diffuse`.
    pub fn new(gpu: &'g Gpu, profile: &HmdProfile, diffuse: &LatLongMap) -> Result<Stereo<'g>, Error> {
        let d = &gpu.device;
        let module = shader(gpu, "warp", include_str!("warp.wgsl"));
        let vf = wgpu::ShaderStages::VERTEX_FRAGMENT;
        let (layout, pl) = layouts(
            gpu,
            "warp",
            &[
                buffer_entry(0, vf, wgpu::BufferBindingType::Storage { read_only: true }),
                buffer_entry(1, vf, wgpu::BufferBindingType::Uniform),
            ],
        );
        let pipe = d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("warp"),
            layout: Some(&pl),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_warp"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: 16,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &wgpu::vertex_attr_array![0 => Float32x2, 1 => Float32x2],
                })],
            },
            primitive: Default::default(),
            depth_stencil: None,
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_warp"),
                compilation_options: Default::default(),
                targets: &[Some(TARGET.into())],
            }),
            multiview_mask: None,
            cache: None,
        });
        let (w, h) = (profile.eye.width, profile.eye.height);
        let meshes = EYES.map(|eye| {
            let (verts, idx) = distortion_mesh(profile, eye);
            let bytes: Vec<u8> = verts.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
            let ib: Vec<u8> = idx.iter().flat_map(|i| i.to_le_bytes()).collect();
            let buf = |c: &[u8], usage| {
                d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("distortion mesh"),
                    contents: c,
                    usage,
                })
            };
            (
                buf(&bytes, wgpu::BufferUsages::VERTEX),
                buf(&ib, wgpu::BufferUsages::INDEX),
            )
        });
        Ok(Stereo {
            gpu,
            left: Renderer::new(gpu, &profile.camera(Eye::Left), diffuse)?,
            right: Renderer::new(gpu, &profile.camera(Eye::Right), diffuse)?,
            profile: profile.clone(),
            pipe,
            layout,
            meshes,
            out: d.create_texture(&texture_desc(
                "side by side",
                2 * w,
                h,
                TARGET,
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            )),
        })
    }

    /// One eye's renderer: its background (that eye's camera video),
    /// probes and glossy maps are set through it.
    pub fn eye(&mut self, eye: Eye) -> &mut Renderer<'g> {
        match eye {
            Eye::Left => &mut self.left,
            Eye::Right => &mut self.right,
        }
    }

    /// Both eyes' renderers.
    pub fn eyes(&mut self) -> (&mut Renderer<'g>, &mut Renderer<'g>) {
        (&mut self.left, &mut self.right)
    }

    /// One eye's passes for `obj` (both eyes run the same).
    pub fn describe_passes(&self, obj: &Object, samples: u32) -> String {
        self.left.describe_passes(std::slice::from_ref(obj), samples)
    }

    /// Shadows for both eyes; `catcher` in the head frame.
    pub fn set_shadows(
        &mut self,
        lights: &[Light],
        world_from_head: glam::DMat3,
        catcher: Option<Catcher>,
    ) -> Result<(), Error> {
        for eye in EYES {
            let t = self.profile.eye_from_head(eye);
            let c = catcher.map(|c| Catcher {
                point: t.apply(c.point),
                ..c
            });
            self.eye(eye).set_shadows(lights, world_from_head, c)?;
        }
        Ok(())
    }

    /// Renders `objects` (posed in the head frame) for both eyes with
    /// `samples` accumulation samples each, pre-distorts them and returns
    /// the side-by-side frame (2·width × height, RGBA).
    pub fn render(&mut self, objects: &[Object], samples: u32) -> Result<Vec<[f32; 4]>, Error> {
        let gpu = self.gpu;
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        for eye in EYES {
            let t = self.profile.eye_from_head(eye);
            let posed: Vec<Object> = objects
                .iter()
                .map(|o| Object {
                    cam_from_object: compose(&t, &o.cam_from_object),
                    ..o.clone()
                })
                .collect();
            self.eye(eye).encode_frame(&mut enc, &posed, samples)?;
        }
        let (w, h) = (self.profile.eye.width, self.profile.eye.height);
        let params = uniform(gpu, &[w as f32, h as f32, 2.0 * w as f32, 0.0]);
        let binds: Vec<wgpu::BindGroup> = [&self.left, &self.right]
            .iter()
            .map(|r| {
                let buf = r.frame_buffer().expect("encode_frame made it");
                bind(
                    gpu,
                    &self.layout,
                    &[(0, buf.as_entire_binding()), (1, params.as_entire_binding())],
                )
            })
            .collect();
        let view = self.out.create_view(&Default::default());
        {
            let mut pass = colour_pass(&mut enc, "lens pre-distortion", &view, Some(wgpu::Color::BLACK));
            pass.set_pipeline(&self.pipe);
            for ((vb, ib), b) in self.meshes.iter().zip(&binds) {
                pass.set_bind_group(0, b, &[]);
                pass.set_vertex_buffer(0, vb.slice(..));
                pass.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..GRID_X * GRID_Y * 6, 0, 0..1);
            }
        }
        read_back(gpu, enc, &self.out)
    }
}

/// a ∘ b.
fn compose(a: &Rigid, b: &Rigid) -> Rigid {
    Rigid {
        rotation: a.rotation * b.rotation,
        translation: a.rotation * b.translation + a.translation,
    }
}

/// The eye's distortion mesh: vertices [display x, y (framebuffer
/// coordinates in the side-by-side target); source x, y (eye pixel
/// centres)] and triangle indices. Vertex (i, j) sits on the framebuffer
/// grid (i·W/GX, j·H/GY), whose pixel-centre coordinate is 0.5 less.
pub fn distortion_mesh(profile: &HmdProfile, eye: Eye) -> (Vec<[f32; 4]>, Vec<u32>) {
    let (w, h) = (profile.eye.width as f64, profile.eye.height as f64);
    let x0 = if eye == Eye::Left { 0.0 } else { w };
    let mut verts = Vec::new();
    for j in 0..=GRID_Y {
        for i in 0..=GRID_X {
            let d = DVec2::new(i as f64 * w / GRID_X as f64, j as f64 * h / GRID_Y as f64);
            let s = profile.predistort(eye, d - 0.5);
            verts.push([(d.x + x0) as f32, d.y as f32, s.x as f32, s.y as f32]);
        }
    }
    let mut idx = Vec::new();
    let row = GRID_X + 1;
    for j in 0..GRID_Y {
        for i in 0..GRID_X {
            let a = j * row + i;
            idx.extend([a, a + 1, a + row, a + 1, a + row + 1, a + row]);
        }
    }
    (verts, idx)
}
