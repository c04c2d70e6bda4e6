//! The camera video as [`Renderer`]'s background, made on the GPU from
//! the eye's codes ([`VideoPath`]): no per-pixel work on the CPU.

use std::time::Duration;

use super::Renderer;
use crate::camera::video::EyeImage;
use crate::error::Error;
use crate::render::video_gpu::VideoPath;

impl Renderer<'_> {
    /// Replaces the video frame with `img`'s codes, linearised through the
    /// response at `exposure` and undistorted by `path` on the GPU — what
    /// [`Renderer::set_background`] of `video::undistort(video::linearise(..))`
    /// gives, to f32 rounding. `path` must be built on this renderer's
    /// [`crate::render::gpu::Gpu`] for its camera (same size and pinhole);
    /// errors name a size, bit-depth, code or exposure mismatch.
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
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        let view = self.background.create_view(&Default::default());
        path.encode(self.gpu, &mut enc, img, exposure, &view)?;
        self.gpu.queue.submit([enc.finish()]);
        Ok(())
    }
}
