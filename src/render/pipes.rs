//! The shading pipelines of `shade.wgsl`, one bind-group layout for all.
//!
//! The pass graph per object: the skin-texture pass runs only for an object
//! with a texture, the glossy pass only for one with a specular weight. In
//! the default (fused, f32) mode they are pipeline-overridable constants
//! (`SKIN`, `GLOSSY`) of one fragment shader, so an object pays only for
//! the passes its material needs; four variants are built once.

use super::cache::VERTEX_LAYOUT;
use super::gpu::{buffer_entry, layouts, shader, tex_entry, Gpu};

/// The target format of the fused passes: f32, so a sun cannot overflow.
pub(crate) const TARGET: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;

/// The layout and pipelines.
pub(crate) struct Pipes {
    pub layout: wgpu::BindGroupLayout,
    /// The video darkened by the catcher's shadows, once per frame.
    pub shadowed: wgpu::RenderPipeline,
    /// Objects, by [`variant`].
    pub mesh: Vec<wgpu::RenderPipeline>,
    /// The paper's blended passes (skin, diffuse, glossy), when the device
    /// can blend f32 targets.
    pub paper: Option<[wgpu::RenderPipeline; 3]>,
}

/// The pipeline variant for an object's passes.
pub(crate) fn variant(skin: bool, glossy: bool) -> usize {
    skin as usize | (glossy as usize) << 1
}

fn uniform_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    buffer_entry(
        binding,
        wgpu::ShaderStages::VERTEX_FRAGMENT,
        wgpu::BufferBindingType::Uniform,
    )
}

impl Pipes {
    pub fn new(gpu: &Gpu) -> Pipes {
        let d = &gpu.device;
        let module = shader(gpu, "shade", include_str!("shade.wgsl"));
        let (layout, pl) = layouts(
            gpu,
            "shade",
            &[
                uniform_entry(0),
                tex_entry(1),
                tex_entry(2),
                tex_entry(3),
                tex_entry(4),
                // The shadows (storage, not uniform: see shade.wgsl).
                buffer_entry(
                    5,
                    wgpu::ShaderStages::VERTEX_FRAGMENT,
                    wgpu::BufferBindingType::Storage { read_only: true },
                ),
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
        );
        let pipeline = |vs: &str, fs: &str, mesh: bool, depth: bool, constants: &[(&str, f64)]| {
            build_pipeline(d, &pl, &module, (vs, fs), mesh, depth, constants, None)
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
        let blendable = d.features().contains(wgpu::Features::FLOAT32_BLENDABLE);
        let paper = blendable.then(|| {
            let keep_alpha = wgpu::BlendComponent {
                src_factor: wgpu::BlendFactor::Zero,
                dst_factor: wgpu::BlendFactor::One,
                operation: wgpu::BlendOperation::Add,
            };
            let blend = |src, dst| wgpu::BlendState {
                color: wgpu::BlendComponent {
                    src_factor: src,
                    dst_factor: dst,
                    operation: wgpu::BlendOperation::Add,
                },
                alpha: keep_alpha,
            };
            let skin = [("SKIN", 1.0)];
            [
                build_pipeline(d, &pl, &module, ("vs_mesh", "fs_paper_skin"), true, true, &skin, None),
                build_pipeline(
                    d,
                    &pl,
                    &module,
                    ("vs_mesh", "fs_paper_diffuse"),
                    true,
                    true,
                    &[],
                    Some(blend(wgpu::BlendFactor::Dst, wgpu::BlendFactor::OneMinusSrcAlpha)),
                ),
                build_pipeline(
                    d,
                    &pl,
                    &module,
                    ("vs_mesh", "fs_paper_glossy"),
                    true,
                    true,
                    &[],
                    Some(blend(wgpu::BlendFactor::One, wgpu::BlendFactor::One)),
                ),
            ]
        });
        Pipes {
            shadowed: pipeline("vs_bg", "fs_shadowed", false, false, &[]),
            mesh,
            paper,
            layout,
        }
    }
}

/// The live video and its differential shadow in one pass
/// (`fs_video_shadowed`): the shading layout as group 0, a video path's
/// (`video_gpu.wgsl`) as group 1.
pub(crate) fn video_shadowed(
    gpu: &Gpu,
    shade: &wgpu::BindGroupLayout,
    video: &wgpu::BindGroupLayout,
) -> wgpu::RenderPipeline {
    let source = concat!(
        include_str!("shade.wgsl"),
        include_str!("video_gpu.wgsl"),
        include_str!("shade/video_shadowed.wgsl")
    );
    let module = shader(gpu, "video + shadows", source);
    let pl = gpu.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("video + shadows"),
        bind_group_layouts: &[Some(shade), Some(video)],
        immediate_size: 0,
    });
    build_pipeline(
        &gpu.device,
        &pl,
        &module,
        ("vs_bg", "fs_video_shadowed"),
        false,
        false,
        &[],
        None,
    )
}

/// One pipeline of the shading layout: `mesh` takes the vertex buffer and
/// depth-tests (LESS and writes; EQUAL without writing when `blend` is set,
/// as the paper's later passes redraw the same surface), `depth` attaches
/// the depth buffer at all.
#[allow(clippy::too_many_arguments)]
fn build_pipeline(
    d: &wgpu::Device,
    pl: &wgpu::PipelineLayout,
    module: &wgpu::ShaderModule,
    (vs, fs): (&str, &str),
    mesh: bool,
    depth: bool,
    constants: &[(&str, f64)],
    blend: Option<wgpu::BlendState>,
) -> wgpu::RenderPipeline {
    let compare = match (mesh, blend.is_some()) {
        (false, _) => wgpu::CompareFunction::Always,
        (true, false) => wgpu::CompareFunction::Less,
        (true, true) => wgpu::CompareFunction::Equal,
    };
    d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(fs),
        layout: Some(pl),
        vertex: wgpu::VertexState {
            module,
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
            depth_write_enabled: Some(mesh && blend.is_none()),
            depth_compare: Some(compare),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module,
            entry_point: Some(fs),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants,
                ..Default::default()
            },
            targets: &[Some(wgpu::ColorTargetState {
                format: TARGET,
                blend,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    })
}
