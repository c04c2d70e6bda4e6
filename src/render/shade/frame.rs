//! One frame's GPU work for [`Renderer`]: uploads, the shadow maps and
//! the shadowed video (once per frame), then each sample's draw — the
//! fused pass per object, or the paper's blended passes.

use super::video::VideoPass;
use super::{Blend, Object, Renderer};
use crate::error::Error;
use crate::render::gpu::{bind, colour_pass, rigid_mat4, storage};
use crate::render::pipes::variant;
use crate::render::shadow::Caster;

/// What a frame's samples share: the mesh slots and the shadow uniform.
pub(super) struct Frame {
    pub slots: Vec<usize>,
    pub shadows: wgpu::Buffer,
    pub shadowed: bool,
}

impl Renderer<'_> {
    /// Uploads what `objects` need, and records the frame's shadow maps and
    /// shadow ratio (once per frame, whatever the samples).
    pub(super) fn prepare(&mut self, enc: &mut wgpu::CommandEncoder, objects: &[Object]) -> Result<Frame, Error> {
        let gpu = self.gpu;
        let mut slots = Vec::with_capacity(objects.len());
        for o in objects {
            if o.probe >= self.probes.len() {
                return Err(Error::invalid(
                    "the render",
                    format!("an object uses probe {} of {}", o.probe, self.probes.len()),
                ));
            }
            slots.push(self.cache.mesh(gpu, o.mesh));
            if let Some(t) = o.texture {
                self.cache.add_skin(gpu, t)?;
            }
        }
        let casters: Vec<Caster> = objects
            .iter()
            .zip(&slots)
            .map(|(o, &slot)| Caster::of(slot, o.mesh, rigid_mat4(&o.cam_from_object)))
            .collect();
        let values = self.shadows.encode(gpu, enc, &self.cache, &casters);
        let frame = Frame {
            shadowed: values[20] > 0.0,
            shadows: storage(gpu, &values),
            slots,
        };
        if frame.shadowed {
            self.jitter = [0.0; 2];
            let b = self.bind(&frame, &self.uniforms(None), 0, &self.white);
            let view = self.shadowed.create_view(&Default::default());
            // The GPU video is made inside this pass (video_shadowed.wgsl);
            // a CPU background is read from its texture.
            let fused = self.video.as_mut().map(|v| v.fused(gpu, &self.pipes.layout));
            let label = if fused.is_some() {
                "video + differential shadows"
            } else {
                "differential shadows"
            };
            let mut pass = colour_pass(enc, label, &view, Some(wgpu::Color::WHITE));
            match (&fused, &self.video) {
                (Some(pipe), Some(v)) => {
                    pass.set_pipeline(pipe);
                    pass.set_bind_group(1, &v.binding.bind, &[]);
                }
                _ => pass.set_pipeline(&self.pipes.shadowed),
            }
            pass.set_bind_group(0, &b, &[]);
            pass.draw(0..3, 0..1);
            self.last_video_pass = fused.map(|_| VideoPass::WithShadows);
        } else if let Some(v) = self.video.as_mut() {
            // No shadows: the video pass alone, into the background, once
            // per uploaded frame.
            if v.stale {
                let view = self.background.create_view(&Default::default());
                v.binding.record(enc, &view);
                v.stale = false;
                self.last_video_pass = Some(VideoPass::Alone);
            } else {
                self.last_video_pass = None;
            }
        } else {
            self.last_video_pass = None;
        }
        Ok(frame)
    }

    /// A bind group of the shading layout.
    fn bind(&self, frame: &Frame, uniforms: &wgpu::Buffer, probe: usize, skin: &wgpu::Texture) -> wgpu::BindGroup {
        let (diffuse, glossy) = &self.probes[probe];
        let view = |t: &wgpu::Texture| t.create_view(&Default::default());
        let views = [
            (1, view(diffuse)),
            (2, view(&self.background)),
            (3, view(glossy)),
            (4, view(skin)),
            (6, self.shadows.view()),
        ];
        let mut resources: Vec<(u32, wgpu::BindingResource)> = views
            .iter()
            .map(|(k, v)| (*k, wgpu::BindingResource::TextureView(v)))
            .collect();
        resources.push((0, uniforms.as_entire_binding()));
        resources.push((5, frame.shadows.as_entire_binding()));
        bind(self.gpu, &self.pipes.layout, &resources)
    }

    /// Records one sample (video, then objects) into `enc`.
    pub(super) fn draw(&mut self, enc: &mut wgpu::CommandEncoder, objects: &[Object], frame: &Frame, jitter: [f32; 2]) {
        self.jitter = jitter;
        let drawn: Vec<(wgpu::BindGroup, usize, usize)> = objects
            .iter()
            .zip(&frame.slots)
            .map(|(o, &slot)| {
                let skin = o.texture.and_then(|t| self.cache.skin(t)).unwrap_or(&self.white);
                let v = variant(o.texture.is_some(), o.specular > 0.0);
                (self.bind(frame, &self.uniforms(Some(o)), o.probe, skin), slot, v)
            })
            .collect();
        // The video (shadowed, if the frame has shadows), alpha 0: a copy,
        // not a pass.
        let video = if frame.shadowed {
            &self.shadowed
        } else {
            &self.background
        };
        enc.copy_texture_to_texture(video.as_image_copy(), self.target.as_image_copy(), self.target.size());
        let view = self.target.create_view(&Default::default());
        let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("environment illumination"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Load,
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
        for ((bg, slot, v), o) in drawn.iter().zip(objects) {
            let m = self.cache.get(*slot);
            pass.set_bind_group(0, bg, &[]);
            pass.set_vertex_buffer(0, m.vertices.slice(..));
            pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint32);
            match (&self.blend, &self.pipes.paper) {
                (Blend::Paper, Some(paper)) => {
                    // Skin, then diffuse, then (only if glossy) glossy.
                    let n = if o.specular > 0.0 { 3 } else { 2 };
                    for p in &paper[..n] {
                        pass.set_pipeline(p);
                        pass.draw_indexed(0..m.count, 0, 0..1);
                    }
                }
                _ => {
                    pass.set_pipeline(&self.pipes.mesh[*v]);
                    pass.draw_indexed(0..m.count, 0, 0..1);
                }
            }
        }
    }
}
