//! The shading pipelines of `shade.wgsl`, one bind-group layout for all.
//!
//! The pass graph per object: the skin-texture pass runs only for an object
//! with a texture, the glossy pass only for one with a specular weight. In
//! the default (fused, f32) mode they are pipeline-overridable constants
//! (`SKIN`, `GLOSSY`) of one fragment shader, so an object pays only for
//! the passes its material needs; four variants are built once.

use super::cache::VERTEX_LAYOUT;
use super::gpu::{tex_entry, Gpu};

/// The target format of the fused passes: f32, so a sun cannot overflow.
pub(crate) const TARGET: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;

/// The layout and pipelines.
pub(crate) struct Pipes {
    pub layout: wgpu::BindGroupLayout,
    /// The video darkened by the catcher's shadows, once per frame.
    pub shadowed: wgpu::RenderPipeline,
    /// Objects, by [`variant`].
    pub mesh: Vec<wgpu::RenderPipeline>,
}

/// The pipeline variant for an object's passes.
pub(crate) fn variant(skin: bool, glossy: bool) -> usize {
    skin as usize | (glossy as usize) << 1
}

fn uniform_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

impl Pipes {
    pub fn new(gpu: &Gpu) -> Pipes {
        let d = &gpu.device;
        let module = d.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("shade"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shade.wgsl").into()),
        });
        let layout = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("shade"),
            entries: &[
                uniform_entry(0),
                tex_entry(1),
                tex_entry(2),
                tex_entry(3),
                tex_entry(4),
                uniform_entry(5),
                wgpu::BindGroupLayoutEntry {
                    binding: 6,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Depth,
                        view_dimension: wgpu::TextureViewDimension::D2Array,
                        multisampled: false,
                    },
                    count: None,
                },
            ],
        });
        let pl = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("shade"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = |vs: &str, fs: &str, mesh: bool, depth: bool, constants: &[(&str, f64)]| {
            d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(fs),
                layout: Some(&pl),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some(vs),
                    compilation_options: Default::default(),
                    buffers: if mesh { &[Some(VERTEX_LAYOUT)] } else { &[] },
                },
                primitive: wgpu::PrimitiveState {
                    cull_mode: None,
                    ..Default::default()
                },
                depth_stencil: depth.then_some(wgpu::DepthStencilState {
                    format: wgpu::TextureFormat::Depth32Float,
                    depth_write_enabled: Some(mesh),
                    depth_compare: Some(if mesh {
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
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants,
                        ..Default::default()
                    },
                    targets: &[Some(TARGET.into())],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let mesh = (0..4)
            .map(|v| {
                let flag = |bit: usize| if v & bit != 0 { 1.0 } else { 0.0 };
                pipeline(
                    "vs_mesh",
                    "fs_mesh",
                    true,
                    true,
                    &[("SKIN", flag(1)), ("GLOSSY", flag(2))],
                )
            })
            .collect();
        Pipes {
            shadowed: pipeline("vs_bg", "fs_shadowed", false, false, &[]),
            mesh,
            layout,
        }
    }
}
