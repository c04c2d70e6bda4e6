//! The pose the loop draws with: the newest tracked marker pose, held for a
//! while when the marker is lost and then hidden, optionally predicted
//! forward to the present.
//!
//! Prediction (constant velocity): from the last two frames the marker was
//! found in, at times t₀ < t₁ with poses (R₀, T₀), (R₁, T₁) of
//! camera ← marker, the angular velocity is ω = log(R₁R₀ᵀ)/(t₁ − t₀) (the
//! rotation vector of the step, per second) and the velocity
//! v = (T₁ − T₀)/(t₁ − t₀); at time t the pose is
//! R(t) = exp(ω (t − t₁)) R₁, T(t) = T₁ + v (t − t₁). For a head turning at
//! a steady rate this is exact; it is the simplest of the predictors
//! surveyed by Azuma & Bishop, *Improving static and dynamic registration
//! in an optical see-through HMD* (SIGGRAPH 1994).

use std::time::Duration;

use crate::geom::{rotation_from_rvec, rvec_from_rotation, Rigid};

/// What the loop does with the objects this frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PoseState {
    /// The marker was found in the frame the pose comes from.
    Tracked,
    /// Lost, drawn at the last pose (within the hold time).
    Held,
    /// Lost for longer than the hold time, or never found: not drawn.
    Hidden,
}

/// One tracking result: the marker's pose (left eye) in frame `seq`, or
/// none when it was not found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tracked {
    /// The frame it was found in.
    pub seq: u64,
    /// That frame's capture time.
    pub captured: Duration,
    /// camera ← marker, or none.
    pub cam_from_marker: Option<Rigid>,
}

/// The pose policy: hold, hide, predict.
#[derive(Clone, Debug)]
pub struct PoseFilter {
    hold: Duration,
    predict: bool,
    /// The newest result taken.
    newest: Option<Tracked>,
    /// The last two frames the marker was found in (older, newer).
    found: [Option<(Duration, Rigid)>; 2],
}

impl PoseFilter {
    /// A filter that holds a lost marker's pose for `hold`, and predicts
    /// when `predict`.
    pub fn new(hold: Duration, predict: bool) -> PoseFilter {
        PoseFilter {
            hold,
            predict,
            newest: None,
            found: [None, None],
        }
    }

    /// Takes a tracking result (older results than the newest are ignored).
    pub fn update(&mut self, t: Tracked) {
        if self.newest.is_some_and(|n| n.seq >= t.seq) {
            return;
        }
        self.newest = Some(t);
        if let Some(p) = t.cam_from_marker {
            self.found = [self.found[1], Some((t.captured, p))];
        }
    }

    /// The newest result's frame, if any.
    pub fn newest_seq(&self) -> Option<u64> {
        self.newest.map(|n| n.seq)
    }

    /// The pose to draw the frame captured at `frame_time` with, shown at
    /// `present` (the prediction's target), and what state it is in.
    pub fn pose(&self, frame_time: Duration, present: Duration) -> (PoseState, Option<Rigid>) {
        let Some(newest) = self.newest else {
            return (PoseState::Hidden, None);
        };
        let Some((t1, p1)) = self.found[1] else {
            return (PoseState::Hidden, None);
        };
        let state = if newest.cam_from_marker.is_some() {
            PoseState::Tracked
        } else if frame_time.saturating_sub(t1) <= self.hold {
            PoseState::Held
        } else {
            return (PoseState::Hidden, None);
        };
        let pose = match (self.predict, self.found[0]) {
            (true, Some((t0, p0))) if t1 > t0 && state == PoseState::Tracked => {
                extrapolate((t0, &p0), (t1, &p1), present)
            }
            _ => p1,
        };
        (state, Some(pose))
    }
}

/// The constant-velocity extrapolation of the module docs to time `t`.
pub fn extrapolate(a: (Duration, &Rigid), b: (Duration, &Rigid), t: Duration) -> Rigid {
    let dt = b.0.as_secs_f64() - a.0.as_secs_f64();
    if !(dt > 0.0) {
        return *b.1;
    }
    let ahead = t.as_secs_f64() - b.0.as_secs_f64();
    let step = rvec_from_rotation(&(b.1.rotation * a.1.rotation.transpose()));
    let velocity = (b.1.translation - a.1.translation) / dt;
    Rigid {
        rotation: rotation_from_rvec(step * (ahead / dt)) * b.1.rotation,
        translation: b.1.translation + velocity * ahead,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DMat3, DVec3};

    fn pose(yaw: f64, x: f64) -> Rigid {
        Rigid {
            rotation: DMat3::from_rotation_y(yaw),
            translation: DVec3::new(x, 0.0, 0.5),
        }
    }

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn a_lost_marker_is_held_then_hidden_then_shown_again() {
        let mut f = PoseFilter::new(ms(50), false);
        assert_eq!(f.pose(ms(0), ms(10)).0, PoseState::Hidden);
        let found = |seq, t| Tracked {
            seq,
            captured: ms(t),
            cam_from_marker: Some(pose(0.1, 0.0)),
        };
        let lost = |seq, t| Tracked {
            seq,
            captured: ms(t),
            cam_from_marker: None,
        };
        f.update(found(0, 0));
        assert_eq!(f.pose(ms(0), ms(10)), (PoseState::Tracked, Some(pose(0.1, 0.0))));
        f.update(lost(1, 20));
        assert_eq!(f.pose(ms(20), ms(30)).0, PoseState::Held);
        f.update(lost(3, 50));
        assert_eq!(f.pose(ms(50), ms(60)).0, PoseState::Held, "50 ms after: still held");
        f.update(lost(4, 51));
        assert_eq!(f.pose(ms(51), ms(61)), (PoseState::Hidden, None));
        // An older result does not undo a newer one.
        f.update(found(2, 40));
        assert_eq!(f.pose(ms(51), ms(61)).0, PoseState::Hidden);
        f.update(found(5, 70));
        assert_eq!(f.pose(ms(70), ms(80)).0, PoseState::Tracked);
    }

    #[test]
    fn prediction_is_exact_for_a_steady_turn() {
        let mut f = PoseFilter::new(ms(50), true);
        // 0.5 rad/s and 0.2 m/s.
        let at = |t: f64| pose(0.5 * t, 0.2 * t);
        for (seq, t) in [(0u64, 0u64), (1, 10)] {
            f.update(Tracked {
                seq,
                captured: ms(t),
                cam_from_marker: Some(at(t as f64 / 1e3)),
            });
        }
        let (_, p) = f.pose(ms(10), ms(35));
        let p = p.unwrap();
        let want = at(0.035);
        assert!((p.rotation - want.rotation)
            .to_cols_array()
            .iter()
            .all(|v| v.abs() < 1e-12));
        assert!((p.translation - want.translation).length() < 1e-12);
        // Without prediction: the last pose.
        let mut g = PoseFilter::new(ms(50), false);
        g.update(Tracked {
            seq: 1,
            captured: ms(10),
            cam_from_marker: Some(at(0.01)),
        });
        assert_eq!(g.pose(ms(10), ms(35)).1, Some(at(0.01)));
    }
}
