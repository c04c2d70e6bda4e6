//! The tracking thread: the render thread hands it each new left-eye frame
//! and never waits for it; the newest result waits in a mailbox. On the
//! virtual clock the loop asks for a given frame's result instead
//! ([`TrackThread::wait_for`]), so tests are deterministic.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use super::pose::Tracked;
use crate::camera::video::EyeImage;
use crate::error::Error;
use crate::geom::Rigid;

/// Finds the marker's pose (camera ← marker) in one eye's frame.
pub trait PoseTracker: Send {
    /// The pose, or none when the marker is not in the frame.
    fn track(&mut self, image: &EyeImage) -> Result<Option<Rigid>, Error>;
}

/// A frame for the tracker.
struct Job {
    seq: u64,
    captured: Duration,
    image: EyeImage,
}

/// A tracking result with the tracker's time on it.
#[derive(Clone, Copy, Debug)]
pub struct Timed {
    /// The result.
    pub tracked: Tracked,
    /// The tracker's time on the frame (wall).
    pub took: Duration,
}

#[derive(Default)]
struct Shared {
    job: Option<Job>,
    results: VecDeque<Timed>,
    closed: bool,
    error: Option<String>,
}

/// The tracker on its own thread (see the module).
pub struct TrackThread {
    shared: Arc<(Mutex<Shared>, Condvar)>,
    handle: Option<std::thread::JoinHandle<()>>,
}

/// Results kept for [`TrackThread::wait_for`].
const KEEP: usize = 64;

impl TrackThread {
    /// Starts `tracker` on a thread of its own.
    pub fn spawn(mut tracker: Box<dyn PoseTracker>) -> TrackThread {
        let shared: Arc<(Mutex<Shared>, Condvar)> = Arc::default();
        let s = shared.clone();
        let handle = std::thread::spawn(move || loop {
            let job = {
                let (lock, cv) = &*s;
                let mut g = lock.lock().unwrap_or_else(|p| p.into_inner());
                loop {
                    if g.closed {
                        return;
                    }
                    if let Some(j) = g.job.take() {
                        break j;
                    }
                    g = cv.wait(g).unwrap_or_else(|p| p.into_inner());
                }
            };
            let start = Instant::now();
            let result = tracker.track(&job.image);
            let took = start.elapsed();
            let (lock, cv) = &*s;
            let mut g = lock.lock().unwrap_or_else(|p| p.into_inner());
            let pose = match result {
                Ok(p) => p,
                Err(e) => {
                    g.error = Some(e.to_string());
                    None
                }
            };
            g.results.push_back(Timed {
                tracked: Tracked {
                    seq: job.seq,
                    captured: job.captured,
                    cam_from_marker: pose,
                },
                took,
            });
            while g.results.len() > KEEP {
                g.results.pop_front();
            }
            cv.notify_all();
        });
        TrackThread {
            shared,
            handle: Some(handle),
        }
    }

    /// Hands it frame `seq` (replacing one it has not started: the newest
    /// frame wins).
    pub fn submit(&self, seq: u64, captured: Duration, image: EyeImage) {
        let (lock, cv) = &*self.shared;
        let mut g = lock.lock().unwrap_or_else(|p| p.into_inner());
        g.job = Some(Job { seq, captured, image });
        cv.notify_all();
    }

    /// The newest result, without waiting.
    pub fn newest(&self) -> Option<Timed> {
        let (lock, _) = &*self.shared;
        lock.lock().unwrap_or_else(|p| p.into_inner()).results.back().copied()
    }

    /// Waits (up to `timeout`) for frame `seq`'s result, or a newer one's.
    pub fn wait_for(&self, seq: u64, timeout: Duration) -> Option<Timed> {
        let (lock, cv) = &*self.shared;
        let mut g = lock.lock().unwrap_or_else(|p| p.into_inner());
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(r) = g.results.iter().find(|r| r.tracked.seq >= seq) {
                return Some(*r);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            g = cv.wait_timeout(g, left).unwrap_or_else(|p| p.into_inner()).0;
        }
    }

    /// The result of exactly frame `seq`, if it is still kept.
    pub fn result_of(&self, seq: u64) -> Option<Timed> {
        let (lock, _) = &*self.shared;
        let g = lock.lock().unwrap_or_else(|p| p.into_inner());
        g.results.iter().find(|r| r.tracked.seq == seq).copied()
    }

    /// The tracker's last error, taken.
    pub fn take_error(&self) -> Option<String> {
        let (lock, _) = &*self.shared;
        lock.lock().unwrap_or_else(|p| p.into_inner()).error.take()
    }
}

impl Drop for TrackThread {
    fn drop(&mut self) {
        {
            let (lock, cv) = &*self.shared;
            lock.lock().unwrap_or_else(|p| p.into_inner()).closed = true;
            cv.notify_all();
        }
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Finds "the marker" in frames whose first code is odd.
    struct Odd;
    impl PoseTracker for Odd {
        fn track(&mut self, image: &EyeImage) -> Result<Option<Rigid>, Error> {
            Ok((image.codes[0] % 2 == 1).then_some(Rigid::IDENTITY))
        }
    }

    fn img(c: u16) -> EyeImage {
        EyeImage {
            width: 1,
            height: 1,
            bit_depth: 8,
            codes: vec![c, 0, 0],
        }
    }

    #[test]
    fn results_come_back_by_frame_and_the_newest_wins() {
        let t = TrackThread::spawn(Box::new(Odd));
        t.submit(0, Duration::ZERO, img(1));
        let r = t.wait_for(0, Duration::from_secs(5)).unwrap();
        assert_eq!(r.tracked.seq, 0);
        assert!(r.tracked.cam_from_marker.is_some());
        t.submit(1, Duration::from_millis(16), img(2));
        let r = t.wait_for(1, Duration::from_secs(5)).unwrap();
        assert!(r.tracked.cam_from_marker.is_none());
        assert_eq!(t.newest().unwrap().tracked.seq, 1);
        assert!(t.result_of(0).is_some());
        assert!(t.wait_for(9, Duration::from_millis(20)).is_none());
    }
}
