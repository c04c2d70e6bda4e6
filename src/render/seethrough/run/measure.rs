//! What the loop measures and writes beside its frames: the registration
//! against the simulator's truth (scoring only) and each eye's PNG.

use std::time::Duration;

use super::{LiveLoop, Truth};
use crate::camera::video::VideoFrame;
use crate::error::Error;
use crate::geom::{rotation_angle_between, Rigid};
use crate::render::hmd::Eye;
use crate::render::seethrough::encode::{eye_half, DisplayEncoder};

impl LiveLoop<'_> {
    /// Registration against the truth of the video frame shown and of the
    /// present (scoring only): the reference points through the drawn pose
    /// and the measured lens, against the true pose and the true lens, in
    /// the camera's own pixels; RMS over the points.
    pub(super) fn score(
        &self,
        pose: Option<Rigid>,
        frame: &VideoFrame,
        presented: Duration,
    ) -> (Option<[f64; 2]>, Option<[f64; 2]>, Option<f64>) {
        let (Some(scorer), Some(pose)) = (&self.inputs.scorer, pose) else {
            return (None, None, None);
        };
        let drawn: [Vec<Option<glam::DVec2>>; 2] = [Eye::Left, Eye::Right].map(|eye| {
            let e = if eye == Eye::Left { 0 } else { 1 };
            let m = self.profile.eye_from_head(eye).compose(&pose);
            self.reference_points
                .iter()
                .map(|p| self.measured.cameras[e].project(m.apply(*p)))
                .collect()
        });
        let rms = |t: &Truth| -> Option<[f64; 2]> {
            let mut out = [0.0; 2];
            for e in 0..2 {
                let mut sum = 0.0;
                for (p, d) in self.reference_points.iter().zip(&drawn[e]) {
                    let q = t.cameras[e].project(t.eye_from_marker[e].apply(*p))?;
                    sum += (q - (*d)?).length_squared();
                }
                out[e] = (sum / self.reference_points.len() as f64).sqrt();
            }
            Some(out)
        };
        let tv = frame.captured.as_secs_f64();
        let tp = presented.as_secs_f64();
        let at_video = scorer(tv).and_then(|t| rms(&t));
        let at_present = scorer(tp);
        let speed = match (&at_present, scorer(tp + 1e-3)) {
            (Some(a), Some(b)) => Some(
                rotation_angle_between(&a.eye_from_marker[0].rotation, &b.eye_from_marker[0].rotation).to_degrees()
                    / 1e-3,
            ),
            _ => None,
        };
        (at_video, at_present.and_then(|t| rms(&t)), speed)
    }

    /// Writes frame `k`'s two eyes (after the lens pre-distortion) as
    /// 8-bit PNGs through each eye's response at the frame's exposure
    /// ([`DisplayEncoder`]).
    pub(super) fn write(
        &self,
        dir: &std::path::Path,
        k: u64,
        image: &[[f32; 4]],
        frame: &VideoFrame,
    ) -> Result<(), Error> {
        let (w, h) = (self.profile.eye.width as usize, self.profile.eye.height as usize);
        let exposure = frame.exposure.as_secs_f64() * frame.gain;
        let rgb = DisplayEncoder::new(&self.measured.responses, exposure).encode(image, w, h)?;
        for (e, name) in ["left", "right"].iter().enumerate() {
            let bytes = eye_half(&rgb, w, h, e);
            let d = dir.join(name);
            std::fs::create_dir_all(&d).map_err(|err| Error::io("creating the frames folder", &d, err))?;
            let png = crate::io::png::encode_8bit(w as u32, h as u32, 3, &bytes)?;
            crate::io::atomic::write_atomic(&d.join(format!("frame-{k:05}.png")), &png)?;
        }
        Ok(())
    }
}
