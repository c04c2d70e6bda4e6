//! A session's output: one renderer (mono) or the stereo pair, and what
//! `--hmd sim` needs — the built-in profile with the capture camera's eyes,
//! and the capture's frame cropped (or padded) to each eye's size.
//!
//! In: the capture scene, an HMD choice. Out: [`Output`], the HMD profile,
//! each eye's video.

use super::options::HmdChoice;
use crate::error::Error;
use crate::render::capture_scene::CaptureScene;
use crate::render::gpu::Gpu;
use crate::render::hmd::HmdProfile;
use crate::render::shade::Renderer;
use crate::render::warp::Stereo;

/// Mono or stereo output.
pub(super) enum Output<'g> {
    Mono(Box<Renderer<'g>>),
    Stereo(Box<Stereo<'g>>),
}

impl<'g> Output<'g> {
    /// The camera's renderer, or for `hmd` the stereo pair, lit by the
    /// scene's diffuse map.
    pub(super) fn new(gpu: &'g Gpu, scene: &CaptureScene, hmd: Option<&HmdChoice>) -> Result<Output<'g>, Error> {
        Ok(match hmd {
            None => Output::Mono(Box::new(Renderer::new(gpu, &scene.camera, &scene.diffuse)?)),
            Some(choice) => {
                let profile = match choice {
                    HmdChoice::Sim => sim_profile(scene),
                    HmdChoice::Profile(path) => HmdProfile::load(path)?,
                };
                Output::Stereo(Box::new(Stereo::new(gpu, &profile, &scene.diffuse)?))
            }
        })
    }

    /// Every renderer: one, or both eyes'.
    pub(super) fn renderers(&mut self) -> Vec<&mut Renderer<'g>> {
        match self {
            Output::Mono(r) => vec![&mut **r],
            Output::Stereo(s) => {
                let s = &mut **s;
                let (l, r) = s.eyes();
                vec![l, r]
            }
        }
    }
}

/// The built-in HMD's lens and IPD, both eyes the capture camera's
/// intrinsics cropped to the profile's eye size.
fn sim_profile(scene: &CaptureScene) -> HmdProfile {
    let mut p = HmdProfile::builtin();
    let c = &scene.camera;
    let (dx, dy) = crop_offset(c.width, c.height, p.eye.width, p.eye.height);
    for i in [&mut p.left, &mut p.right] {
        i.fx = c.fx;
        i.fy = c.fy;
        i.cx = c.cx - dx as f64;
        i.cy = c.cy - dy as f64;
    }
    p.name = format!("{} with the capture camera's eyes", p.name);
    p
}

/// Where a w×h window centred on an sw×sh image starts (negative: padded).
pub(super) fn crop_offset(sw: u32, sh: u32, w: u32, h: u32) -> (i64, i64) {
    ((sw as i64 - w as i64) / 2, (sh as i64 - h as i64) / 2)
}

/// The w×h window centred on `src` (black where it runs off).
pub(super) fn crop_centred(src: &[[f32; 3]], sw: u32, sh: u32, w: u32, h: u32) -> Vec<[f32; 3]> {
    let (dx, dy) = crop_offset(sw, sh, w, h);
    (0..h as i64)
        .flat_map(|y| (0..w as i64).map(move |x| (x + dx, y + dy)))
        .map(|(x, y)| {
            if x >= 0 && y >= 0 && x < sw as i64 && y < sh as i64 {
                src[(y * sw as i64 + x) as usize]
            } else {
                [0.0; 3]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crop_is_centred_and_pads_with_black() {
        // 4×2 source, values by index.
        let src: Vec<[f32; 3]> = (0..8).map(|k| [k as f32; 3]).collect();
        assert_eq!(crop_offset(4, 2, 2, 2), (1, 0));
        let c = crop_centred(&src, 4, 2, 2, 2);
        assert_eq!(c.iter().map(|p| p[0]).collect::<Vec<_>>(), [1.0, 2.0, 5.0, 6.0]);
        // Larger than the source: padded on both sides.
        let p = crop_centred(&src, 4, 2, 6, 2);
        assert_eq!(
            p.iter().map(|p| p[0]).collect::<Vec<_>>()[..6],
            [0.0, 0.0, 1.0, 2.0, 3.0, 0.0]
        );
    }
}
