//! What the live loop measured, frame by frame, and its summary: latency
//! (per stage and end to end), registration against the simulator's truth
//! (scoring only), frame rate, dropped, stale and late frames, the budget's
//! choice. Written as JSON (`--report FILE`) and printed as a summary.

use serde::Serialize;

use super::budget::Choice;
use super::pose::PoseState;

/// One presented frame.
#[derive(Clone, Debug, Serialize)]
pub struct FrameRecord {
    /// The loop's frame number.
    pub frame: u64,
    /// The video frame shown (its source's seq).
    pub seq: u64,
    /// No new video came: the last frame was shown again.
    pub stale: bool,
    /// The video frame's capture time (mid-exposure), ms on the loop's clock.
    pub captured_ms: f64,
    /// From capture to the video's upload, ms.
    pub upload_ms: f64,
    /// The tracker's time on the frame the pose came from, ms (wall).
    pub tracking_ms: f64,
    /// Which frame's tracking the pose came from.
    pub pose_seq: Option<u64>,
    /// The render (both eyes, every sample), ms (wall).
    pub render_ms: f64,
    /// Pre-distortion and read-back (headless) or present (window), ms.
    pub present_ms: f64,
    /// From capture to present (or read-back), ms on the loop's clock.
    pub latency_ms: f64,
    /// Over the frame budget.
    pub late: bool,
    /// Tracked, held or hidden.
    pub pose: PoseState,
    /// Samples and shadow lights drawn.
    pub samples: u32,
    /// Shadow lights drawn.
    pub lights: usize,
    /// The object's reference points against the truth of the video frame
    /// shown, px RMS, left and right (scoring; none when hidden or without
    /// truth).
    pub registration_px: Option<[f64; 2]>,
    /// The same against the truth at the present time ("motion to photon").
    pub world_px: Option<[f64; 2]>,
    /// The head's angular speed at the present, degrees per second (truth).
    pub head_deg_per_s: Option<f64>,
    /// A new probe was swapped in before this frame.
    pub swapped: bool,
}

/// p50, p99 and max of a sample.
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct Spread {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

impl Spread {
    /// Of `v` (empty: zeros).
    pub fn of(v: impl IntoIterator<Item = f64>) -> Spread {
        let mut v: Vec<f64> = v.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return Spread::default();
        }
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
        Spread {
            p50: at(0.5),
            p99: at(0.99),
            max: v[v.len() - 1],
            mean: v.iter().sum::<f64>() / v.len() as f64,
        }
    }
}

/// The run's summary and every frame.
#[derive(Clone, Debug, Serialize)]
pub struct LiveReport {
    /// The video source.
    pub source: String,
    /// The adapter.
    pub adapter: String,
    /// Whether timings are on the virtual clock.
    pub virtual_clock: bool,
    /// Frames presented (the whole run; the spreads and `per_frame` cover
    /// the last [`super::run::KEEP_RECORDS`] of them when it ran longer).
    pub frames: u64,
    /// Presented frames per second (wall).
    pub fps: f64,
    /// Frames the source dropped or that arrived and were overtaken.
    pub dropped: u64,
    /// Frames shown again because no new video came.
    pub stale: u64,
    /// Frames over the budget.
    pub late: u64,
    /// Capture → present, ms.
    pub latency_ms: Spread,
    /// Capture → upload, ms.
    pub upload_ms: Spread,
    /// Tracking, ms.
    pub tracking_ms: Spread,
    /// Render, ms.
    pub render_ms: Spread,
    /// Pre-distortion and read-back or present, ms.
    pub present_ms: Spread,
    /// Registration against the video shown, px, per eye (over the frames
    /// with a pose and truth).
    pub registration_px: [Spread; 2],
    /// Registration against the world at the present, px, per eye.
    pub world_px: [Spread; 2],
    /// What the budget chose last.
    pub choice: Choice,
    /// The frame budget, ms.
    pub budget_ms: Option<f64>,
    /// Frames tracked, held and hidden.
    pub tracked: u64,
    /// Frames drawn at a held pose.
    pub held: u64,
    /// Frames with the objects hidden.
    pub hidden: u64,
    /// Frames before which a new probe was swapped in.
    pub swaps: Vec<u64>,
    /// Messages for the operator (a camera that stopped, a lost marker).
    pub messages: Vec<String>,
    /// Every frame (the last [`super::run::KEEP_RECORDS`]).
    pub per_frame: Vec<FrameRecord>,
}

impl LiveReport {
    /// A one-paragraph summary for stdout.
    pub fn summary(&self) -> String {
        let reg = |s: &[Spread; 2]| {
            format!(
                "L {:.2}/{:.2} R {:.2}/{:.2} px (p50/p99)",
                s[0].p50, s[0].p99, s[1].p50, s[1].p99
            )
        };
        let mut out = format!(
            "{} frames from {} on {}{}: {:.1} fps; latency p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms \
             (upload {:.2}, tracking {:.2}, render {:.2}, present {:.2} ms p50); {} dropped, {} stale, {} late; \
             {} samples, {} shadow lights{}; registration {}; against the world at present {}; \
             tracked {}, held {}, hidden {}",
            self.frames,
            self.source,
            self.adapter,
            if self.virtual_clock { " (virtual clock)" } else { "" },
            self.fps,
            self.latency_ms.p50,
            self.latency_ms.p99,
            self.latency_ms.max,
            self.upload_ms.p50,
            self.tracking_ms.p50,
            self.render_ms.p50,
            self.present_ms.p50,
            self.dropped,
            self.stale,
            self.late,
            self.choice.samples,
            self.choice.lights,
            self.budget_ms
                .map(|b| format!(" (budget {b:.2} ms)"))
                .unwrap_or_default(),
            reg(&self.registration_px),
            reg(&self.world_px),
            self.tracked,
            self.held,
            self.hidden,
        );
        if !self.swaps.is_empty() {
            out += &format!("; new probes before frames {:?}", self.swaps);
        }
        for m in &self.messages {
            out += &format!("\n  {m}");
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_the_order_statistics() {
        let s = Spread::of((1..=100).map(|v| v as f64));
        assert_eq!((s.p50, s.p99, s.max), (51.0, 99.0, 100.0));
        assert!((s.mean - 50.5).abs() < 1e-12);
        assert_eq!(Spread::of([f64::NAN]), Spread::default());
    }
}
