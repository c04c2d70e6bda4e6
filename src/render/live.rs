//! Live illumination updates: the capture pipeline sends each new probe's
//! maps down a bounded crossbeam channel; the frame loop takes the newest
//! between frames and swaps it in. Everything slow (reading and decoding
//! the EXRs) happens on the sender's side, so the render thread only
//! uploads a few small textures (a 128×64 diffuse map is 128 KiB) and no
//! frame stalls.

use std::path::Path;

use crossbeam_channel::{bounded, Receiver, Sender, TryRecvError};
use glam::DVec3;

use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::illum::lights::{read_lights, Light};

/// A capture's illumination, ready to upload.
#[derive(Clone, Debug)]
pub struct Illumination {
    /// Which capture it came from.
    pub name: String,
    /// The probe's position (probe frame), metres.
    pub position: DVec3,
    /// E(n)/π by world normal.
    pub diffuse: LatLongMap,
    /// The glossy map, if the scene needs one.
    pub glossy: Option<LatLongMap>,
    /// The dominant lights (shadows).
    pub lights: Vec<Light>,
}

impl Illumination {
    /// Reads a capture folder's maps and lights (`lights.json` may be
    /// absent: no lights).
    pub fn load(dir: &Path, glossy_exponent: Option<f64>) -> Result<Illumination, Error> {
        let p = super::probes::Probe::load(dir, glossy_exponent, false)?;
        let lights_path = dir.join("lights.json");
        Ok(Illumination {
            name: p.name,
            position: p.position,
            diffuse: p.diffuse,
            glossy: p.glossy,
            lights: if lights_path.exists() {
                read_lights(&lights_path)?
            } else {
                Vec::new()
            },
        })
    }
}

/// A channel for new illumination; `capacity` bounds what waits (the
/// renderer only wants the newest, so 1–2 is plenty).
pub fn channel(capacity: usize) -> (Sender<Illumination>, Receiver<Illumination>) {
    bounded(capacity.max(1))
}

/// The newest illumination waiting on `rx`, if any, dropping older ones;
/// `Err` once the sender is gone and nothing is left.
pub fn newest(rx: &Receiver<Illumination>) -> Result<Option<Illumination>, Error> {
    let mut last = None;
    loop {
        match rx.try_recv() {
            Ok(i) => last = Some(i),
            Err(TryRecvError::Empty) => return Ok(last),
            Err(TryRecvError::Disconnected) if last.is_some() => return Ok(last),
            Err(TryRecvError::Disconnected) => {
                return Err(Error::bad_input("<render>", "the illumination feed closed"));
            }
        }
    }
}
