//! The camera video as [`Renderer`]'s background, made on the GPU from
//! the eye's codes ([`VideoPath`]): no per-pixel work on the CPU.
//!
//! The frame's codes are uploaded when it is set; the pass that makes the
//! video is recorded with the frame ([`Renderer::prepare`]). With shadows
//! on, the video is made inside the differential-shadow pass
//! (`video_shadowed.wgsl`): linearised, undistorted and darkened in one
//! full-screen pass, with no intermediate video texture. Without shadows
//! the video pass writes the background once per uploaded frame.

use std::time::Duration;

use super::Renderer;
use crate::camera::video::EyeImage;
use crate::error::Error;
use crate::render::video_gpu::{VideoBinding, VideoPath};

impl Renderer<'_> {
    /// Replaces the video frame with `img`'s codes, linearised through the
    /// response at `exposure` and undistorted by `path` on the GPU — what
    /// [`Renderer::set_background`] of `video::undistort(video::linearise(..))`
    /// gives, to f32 rounding. `path` must be built on this renderer's
    /// [`crate::render::gpu::Gpu`] for its camera (same size and pinhole);
    /// errors name a size, bit-depth, code or exposure mismatch.
    ///
    /// The codes are uploaded now (into `path`, which holds one frame: the
    /// last uploaded) and made into video by the next frame's passes — in
    /// the differential-shadow pass itself when shadows are on.
    pub fn set_background_video(&mut self, path: &VideoPath, img: &EyeImage, exposure: Duration) -> Result<(), Error> {
        let (a, b) = (&self.camera, path.camera());
        if (a.width, a.height) != (b.width, b.height) {
            return Err(Error::invalid(
                "the render",
                format!(
                    "the video path is for a {}×{} camera, the renderer's is {}×{}: build each eye's VideoPath from that eye's camera",
                    b.width, b.height, a.width, a.height
                ),
            ));
        }
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * x.abs().max(y.abs()).max(1.0);
        if !(close(a.fx, b.fx) && close(a.fy, b.fy) && close(a.cx, b.cx) && close(a.cy, b.cy)) {
            return Err(Error::invalid(
                "the render",
                format!(
                    "the video path undistorts onto the pinhole fx {} fy {} cx {} cy {}, the renderer projects through fx {} fy {} cx {} cy {}: build the VideoPath from the renderer's camera",
                    b.fx, b.fy, b.cx, b.cy, a.fx, a.fy, a.cx, a.cy
                ),
            ));
        }
        path.upload(self.gpu, img, exposure)?;
        // The one-pass pipeline depends only on the layouts: keep it.
        let fused = self.video.take().and_then(|v| v.fused);
        self.video = Some(LiveVideo {
            binding: path.binding(),
            stale: true,
            fused,
        });
        Ok(())
    }
}

/// How a frame made its GPU video.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum VideoPass {
    /// Inside the differential-shadow pass.
    WithShadows,
    /// Its own pass, into the background.
    Alone,
}

/// The renderer's GPU video: the path's handles, whether the background
/// texture lags the last upload, and the one-pass pipeline once built.
pub(crate) struct LiveVideo {
    pub binding: VideoBinding,
    pub stale: bool,
    fused: Option<wgpu::RenderPipeline>,
}

impl LiveVideo {
    /// The video + shadow pipeline, built on first use.
    pub fn fused(&mut self, gpu: &crate::render::gpu::Gpu, shade: &wgpu::BindGroupLayout) -> wgpu::RenderPipeline {
        self.fused
            .get_or_insert_with(|| crate::render::pipes::video_shadowed(gpu, shade, &self.binding.layout))
            .clone()
    }
}
