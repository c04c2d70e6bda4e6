//! Live illumination updates: the capture pipeline sends each new probe's
//! maps down a bounded crossbeam channel; the frame loop takes the newest
//! between frames and swaps it in. Everything slow (reading and decoding
//! the EXRs) happens on the sender's side, so the render thread only
//! uploads a few small textures (a 128×64 diffuse map is 128 KiB) and no
//! frame stalls.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver, Sender, TryRecvError};
use glam::DVec3;

use crate::api::{Call, Event, Request};
use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::illum::lights::{read_lights_in, Light};
use crate::manifest::is_complete_capture;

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
        Ok(Illumination {
            name: p.name,
            position: p.position,
            diffuse: p.diffuse,
            glossy: p.glossy,
            lights: read_lights_in(dir)?,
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
                return Err(Error::invalid(
                    "the illumination feed",
                    "it closed before sending a probe: is the daemon (or the watched folder) still there?",
                ));
            }
        }
    }
}

/// Watches `dir` (a captures folder) from a thread, every `every`, and sends
/// each capture that appears complete — a `capture-*` folder whose manifest
/// says `complete`; staging and `.failed` folders never are — as a new
/// illumination, in name (time) order; captures already there at the start
/// are skipped unless `include_existing`. A capture that cannot be read is
/// logged and skipped. The thread ends at the first send after the
/// receiver is dropped, or with the process.
pub fn watch(
    dir: PathBuf,
    glossy_exponent: Option<f64>,
    every: Duration,
    include_existing: bool,
) -> Receiver<Illumination> {
    let (tx, rx) = channel(2);
    // Capture folders by name; a manifest is read only for folders not
    // seen yet (a long-running captures folder holds many).
    let candidates = |dir: &Path| -> Vec<PathBuf> {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return Vec::new();
        };
        let mut v: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        v.sort();
        v
    };
    let mut seen: Vec<PathBuf> = if include_existing {
        Vec::new()
    } else {
        candidates(&dir)
            .into_iter()
            .filter(|p| is_complete_capture(p))
            .collect()
    };
    std::thread::spawn(move || loop {
        for p in candidates(&dir) {
            if seen.contains(&p) || !is_complete_capture(&p) {
                continue;
            }
            seen.push(p.clone());
            match Illumination::load(&p, glossy_exponent) {
                Ok(ill) => {
                    if tx.send(ill).is_err() {
                        return;
                    }
                }
                Err(e) => tracing::warn!("skipping {}: {e}", p.display()),
            }
        }
        std::thread::sleep(every);
    });
    rx
}

/// Subscribes to a `lightprobe serve` daemon at `socket` from a thread and
/// sends each capture its [`Event::Illumination`] events announce, loaded
/// from the capture folder the event names (the pipeline's own feed). The
/// thread ends when the daemon closes the connection or the receiver is
/// dropped.
pub fn subscribe(socket: PathBuf, glossy_exponent: Option<f64>) -> Result<Receiver<Illumination>, Error> {
    use std::io::{BufRead, BufReader, Write};
    let mut stream = std::os::unix::net::UnixStream::connect(&socket)
        .map_err(|e| Error::io("cannot reach the daemon (is `lightprobe serve` running?)", &socket, e))?;
    let mut request = serde_json::to_vec(&Call::from(Request::Subscribe))
        .map_err(|e| Error::bad_input(&socket, format!("cannot write the subscribe request: {e}")))?;
    request.push(b'\n');
    stream
        .write_all(&request)
        .map_err(|e| Error::io("cannot subscribe", &socket, e))?;
    let (tx, rx) = channel(2);
    std::thread::spawn(move || {
        let reader = BufReader::new(stream);
        for line in reader.lines() {
            let Ok(line) = line else { return };
            // The subscribe reply, and events this feed does not know (a
            // newer daemon's), are not illumination: skipped.
            let Ok(Event::Illumination { dir, .. }) = serde_json::from_str::<Event>(&line) else {
                continue;
            };
            match Illumination::load(&dir, glossy_exponent) {
                Ok(ill) => {
                    if tx.send(ill).is_err() {
                        return;
                    }
                }
                Err(e) => tracing::warn!("skipping {}: {e}", dir.display()),
            }
        }
    });
    Ok(rx)
}
