//! Traced radiance shared across camera opens.
//!
//! Tracing the scene is the expensive part of opening a simulated camera,
//! and the daemon opens the camera for every job. The scene is static, so a
//! small process-wide cache ([`TraceCache::global`]) keeps the last few
//! traces as `Arc<RadianceImage>`, keyed by everything that enters the trace
//! ([`TraceKey`]): the simulator's parameters with the fields that do not
//! (seed, sensor, timing, flicker, faults) reset, so that a parameter added
//! later is part of the key unless it is listed here as not traced; and the
//! environment's content — the procedural sky's parameters, or a lat-long
//! map's size and a hash of its texels — so that the same file read twice
//! hits and an edited one does not, whatever its path.
//!
//! Bounded by entries and by bytes (least recently used goes first; an image
//! over the byte bound is traced but not kept), so memory stays bounded.

use std::collections::VecDeque;
use std::hash::Hasher;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, LazyLock, Mutex};

use super::params::SimParams;
use super::scene::RadianceImage;
use crate::envmap::Environment;

/// What a trace depends on.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceKey {
    /// The parameters, with those that do not enter the trace at their defaults.
    params: SimParams,
    env: EnvIdentity,
}

/// An environment by content.
#[derive(Clone, Debug, PartialEq)]
enum EnvIdentity {
    /// The procedural sky's parameters, as `Debug` writes them (every
    /// field; floats in their shortest round-trip form, so distinct values
    /// give distinct text).
    Procedural(String),
    /// A lat-long map: its size and a 64-bit hash of its texels' bits.
    LatLong { width: u32, height: u32, hash: u64 },
}

impl TraceKey {
    /// The key of tracing `env` with `params`.
    pub fn new(params: &SimParams, env: &Environment) -> Self {
        let d = SimParams::default();
        // Struct update from `params`: any field not named here is traced.
        let params = SimParams {
            seed: d.seed,
            profile: d.profile,
            environment: d.environment,
            sensor: d.sensor,
            frame_interval_s: d.frame_interval_s,
            latency_frames: d.latency_frames,
            queued_buffers: d.queued_buffers,
            exposure_max_s: d.exposure_max_s,
            exposure_min_s: d.exposure_min_s,
            dynamic_framerate: d.dynamic_framerate,
            gain_max: d.gain_max,
            flicker: d.flicker,
            faults: d.faults,
            realtime: d.realtime,
            pixel_format: d.pixel_format,
            ..params.clone()
        };
        let env = match env {
            Environment::Procedural(sky) => EnvIdentity::Procedural(format!("{sky:?}")),
            Environment::LatLong(map) => {
                let mut h = std::collections::hash_map::DefaultHasher::new();
                let mut buf = Vec::with_capacity(1 << 16);
                for chunk in map.pixels.chunks(4096) {
                    buf.clear();
                    buf.extend(chunk.iter().flatten().flat_map(|v| v.to_bits().to_le_bytes()));
                    h.write(&buf);
                }
                EnvIdentity::LatLong {
                    width: map.width,
                    height: map.height,
                    hash: h.finish(),
                }
            }
        };
        TraceKey { params, env }
    }
}

fn bytes(r: &RadianceImage) -> usize {
    r.pixels.len() * std::mem::size_of::<[f32; 3]>() + r.ball_coverage.len() * std::mem::size_of::<f32>()
}

/// A bounded cache of traces.
pub struct TraceCache {
    /// Least recently used first.
    entries: Mutex<VecDeque<(TraceKey, Arc<RadianceImage>)>>,
    max_entries: usize,
    max_bytes: usize,
    traces: AtomicU64,
}

/// The process-wide cache: 4 traces, 256 MiB (a default 1280 × 960 trace is
/// 19.7 MB).
static GLOBAL: LazyLock<TraceCache> = LazyLock::new(|| TraceCache::new(4, 256 << 20));

impl TraceCache {
    /// An empty cache holding at most `max_entries` traces of `max_bytes` in all.
    pub fn new(max_entries: usize, max_bytes: usize) -> Self {
        TraceCache {
            entries: Mutex::new(VecDeque::new()),
            max_entries,
            max_bytes,
            traces: AtomicU64::new(0),
        }
    }

    /// The cache every [`super::SimCamera`] opens through.
    pub fn global() -> &'static TraceCache {
        &GLOBAL
    }

    /// How many times this cache has traced (missed) so far.
    pub fn traces(&self) -> u64 {
        self.traces.load(Ordering::Relaxed)
    }

    /// The trace of `key`: kept, or made by `trace` (outside the lock, so
    /// other opens proceed meanwhile) and kept.
    pub fn get_or_trace(&self, key: TraceKey, trace: impl FnOnce() -> RadianceImage) -> Arc<RadianceImage> {
        if let Some(hit) = self.take(&key) {
            return hit;
        }
        let image = Arc::new(trace());
        self.traces.fetch_add(1, Ordering::Relaxed);
        // Another open may have traced the same key meanwhile: keep one.
        if let Some(hit) = self.take(&key) {
            return hit;
        }
        let size = bytes(&image);
        if size <= self.max_bytes && self.max_entries > 0 {
            let mut entries = self.entries.lock().unwrap_or_else(|e| e.into_inner());
            entries.push_back((key, image.clone()));
            let mut total: usize = entries.iter().map(|(_, r)| bytes(r)).sum();
            while entries.len() > self.max_entries || total > self.max_bytes {
                match entries.pop_front() {
                    Some((_, r)) => total -= bytes(&r),
                    None => break,
                }
            }
        }
        image
    }

    /// The entry for `key`, moved to the most recently used end.
    fn take(&self, key: &TraceKey) -> Option<Arc<RadianceImage>> {
        let mut entries = self.entries.lock().unwrap_or_else(|e| e.into_inner());
        let i = entries.iter().position(|(k, _)| k == key)?;
        let entry = entries.remove(i)?;
        let image = entry.1.clone();
        entries.push_back(entry);
        Some(image)
    }
}

#[cfg(test)]
mod tests;
