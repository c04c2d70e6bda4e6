//! The frame budget: which accumulation samples and how many shadow lights
//! fit the target frame rate, from measured pass times — "model only what
//! a scene requires", in time.
//!
//! A frame with s samples and l shadow lights costs, on this renderer,
//!
//!   T(s, l) = b₀ + b₁·l + s·(b₂ + b₃·l)
//!
//! b₀: the video upload, pre-distortion and read-back; b₁: one shadow map
//! per light, drawn once a frame; b₂: one sample's shading; b₃: one shadow
//! lookup per light per sample. The loop first **probes**: a few frames at
//! each corner of the (s, l) range, their median times solving the four
//! b's exactly (fewer where the range is a line or a point). Then it
//! **chooses**: every light the scene has (up to the cap) before samples
//! — a missing shadow is seen, a sample more of antialiasing much less —
//! then the most samples, a power of two, such that T ≤ 85% of the budget
//! (headroom for the frame-to-frame spread). While it runs, a frame whose
//! render is over the budget three times in a row rescales the model by
//! measured/predicted and chooses again, so a pass that slows down (a
//! thermal throttle, another process, a bigger object) costs samples or
//! lights and not frames. A frame is **late** only when its time is over
//! the budget itself.

/// Frames per probed corner.
pub const PROBE_FRAMES: usize = 3;
/// The fraction of the budget the choice may fill.
pub const HEADROOM: f64 = 0.85;
/// Frames over budget in a row before the model is rescaled.
pub const OVER_STREAK: u32 = 3;

/// What the budget chose.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Choice {
    /// Accumulation samples.
    pub samples: u32,
    /// Shadow lights.
    pub lights: usize,
    /// The model's frame time for it, ms (none before the probe ends or
    /// without a budget).
    pub predicted_ms: Option<f64>,
}

/// The chooser (see the module).
#[derive(Clone, Debug)]
pub struct Budget {
    budget_ms: Option<f64>,
    max_samples: u32,
    lights: usize,
    probe: Vec<(u32, usize)>,
    /// Observations (samples, lights, ms) during the probe.
    seen: Vec<(u32, usize, f64)>,
    model: Option<[f64; 4]>,
    chosen: Choice,
    over: u32,
    /// Times the choice changed after the probe.
    pub rechosen: u32,
}

impl Budget {
    /// A budget of `target_hz` (0: none) for up to `max_samples` samples and
    /// the `lights` shadow lights the scene has (already capped).
    pub fn new(target_hz: f64, max_samples: u32, lights: usize) -> Budget {
        let max_samples = max_samples.max(1);
        let full = Choice {
            samples: max_samples,
            lights,
            predicted_ms: None,
        };
        let budget_ms = (target_hz > 0.0).then(|| 1e3 / target_hz);
        let mut probe = Vec::new();
        if budget_ms.is_some() {
            for s in [1, max_samples] {
                for l in [0, lights] {
                    if !probe.contains(&(s, l)) {
                        probe.extend(std::iter::repeat_n((s, l), PROBE_FRAMES));
                    }
                }
            }
        }
        Budget {
            budget_ms,
            max_samples,
            lights,
            probe,
            seen: Vec::new(),
            model: None,
            chosen: full,
            over: 0,
            rechosen: 0,
        }
    }

    /// The budget, ms.
    pub fn budget_ms(&self) -> Option<f64> {
        self.budget_ms
    }

    /// Whether it is still probing.
    pub fn probing(&self) -> bool {
        self.seen.len() < self.probe.len()
    }

    /// The samples and lights for the next frame.
    pub fn next(&self) -> (u32, usize) {
        match self.probe.get(self.seen.len()) {
            Some(&c) => c,
            None => (self.chosen.samples, self.chosen.lights),
        }
    }

    /// The current choice.
    pub fn choice(&self) -> Choice {
        self.chosen
    }

    /// Whether a frame of `ms` is late.
    pub fn is_late(&self, ms: f64) -> bool {
        self.budget_ms.is_some_and(|b| ms > b)
    }

    /// Records a frame rendered with (`samples`, `lights`) in `ms`.
    pub fn record(&mut self, samples: u32, lights: usize, ms: f64) {
        let Some(budget) = self.budget_ms else { return };
        if self.probing() {
            self.seen.push((samples, lights, ms));
            if !self.probing() {
                self.model = Some(self.fit());
                self.choose(budget);
            }
            return;
        }
        if (samples, lights) != (self.chosen.samples, self.chosen.lights) {
            return;
        }
        if ms > budget {
            self.over += 1;
        } else {
            self.over = 0;
        }
        if self.over >= OVER_STREAK {
            let predicted = self.chosen.predicted_ms.unwrap_or(ms).max(1e-6);
            if let Some(m) = &mut self.model {
                m.iter_mut().for_each(|b| *b *= ms / predicted);
            }
            self.over = 0;
            let before = self.chosen;
            self.choose(budget);
            if (before.samples, before.lights) != (self.chosen.samples, self.chosen.lights) {
                self.rechosen += 1;
            }
        }
    }

    /// The model's time for (s, l).
    pub fn predict(&self, s: u32, l: usize) -> Option<f64> {
        let [b0, b1, b2, b3] = self.model?;
        let (s, l) = (s as f64, l as f64);
        Some(b0 + b1 * l + s * (b2 + b3 * l))
    }

    /// The median time of each probed corner, and the b's through them.
    fn fit(&self) -> [f64; 4] {
        let median = |s: u32, l: usize| -> Option<f64> {
            let mut v: Vec<f64> = self.seen.iter().filter(|o| (o.0, o.1) == (s, l)).map(|o| o.2).collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied()
        };
        let (sm, lm) = (self.max_samples, self.lights);
        let t11 = median(1, 0).unwrap_or(0.0);
        // Along samples: T(sm, 0) − T(1, 0) = (sm − 1)·b₂.
        let b2 = match median(sm, 0) {
            Some(t) if sm > 1 => ((t - t11) / (sm - 1) as f64).max(0.0),
            _ => 0.0,
        };
        // Along lights at s = 1: T(1, l) − T(1, 0) = l·(b₁ + b₃).
        let (b1, b3) = match (median(1, lm), median(sm, lm)) {
            (Some(t1l), tsl) if lm > 0 => {
                let per_light = ((t1l - t11) / lm as f64).max(0.0);
                // The cross term from the fourth corner, if there is one.
                let b3 = match tsl {
                    Some(t) if sm > 1 => {
                        let rest = t - (t11 - b2) - per_light * lm as f64 - sm as f64 * b2;
                        (rest / ((sm - 1) as f64 * lm as f64)).max(0.0)
                    }
                    _ => 0.0,
                };
                ((per_light - b3).max(0.0), b3)
            }
            _ => (0.0, 0.0),
        };
        [(t11 - b2).max(0.0), b1, b2, b3]
    }

    /// Every light first, then the most samples (powers of two) in the
    /// headroom; at least (1, 0).
    fn choose(&mut self, budget: f64) {
        let fits = |s: u32, l: usize| self.predict(s, l).is_some_and(|t| t <= HEADROOM * budget);
        let lights = (0..=self.lights).rev().find(|&l| fits(1, l)).unwrap_or(0);
        let samples = std::iter::successors(Some(1u32), |s| Some(s * 2))
            .take_while(|&s| s <= self.max_samples)
            .filter(|&s| fits(s, lights))
            .last()
            .unwrap_or(1);
        self.chosen = Choice {
            samples,
            lights,
            predicted_ms: self.predict(samples, lights),
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A renderer whose passes cost what the module's model says.
    fn cost(b: [f64; 4], s: u32, l: usize) -> f64 {
        b[0] + b[1] * l as f64 + s as f64 * (b[2] + b[3] * l as f64)
    }

    fn run(budget: &mut Budget, b: [f64; 4], frames: usize) {
        for _ in 0..frames {
            let (s, l) = budget.next();
            budget.record(s, l, cost(b, s, l));
        }
    }

    #[test]
    fn the_probe_recovers_the_pass_times_and_the_choice_fits() {
        let b = [2.0, 1.0, 0.5, 0.1];
        let mut g = Budget::new(90.0, 16, 4);
        assert!(g.probing());
        run(&mut g, b, 4 * PROBE_FRAMES);
        assert!(!g.probing());
        for (s, l) in [(1, 0), (16, 4), (4, 2), (8, 1)] {
            assert!((g.predict(s, l).unwrap() - cost(b, s, l)).abs() < 1e-9, "({s}, {l})");
        }
        // 11.1 ms × 0.85 = 9.44 ms: 4 lights (2 + 4 + s·0.9) leave 2
        // samples (7.8 ms; 4 would be 9.6 ms).
        let c = g.choice();
        assert_eq!((c.samples, c.lights), (2, 4));
        assert!(c.predicted_ms.unwrap() <= HEADROOM * 1e3 / 90.0);
    }

    #[test]
    fn a_slowed_pass_costs_samples_then_lights_and_lateness_is_the_budget() {
        let mut g = Budget::new(90.0, 16, 4);
        run(&mut g, [2.0, 1.0, 0.5, 0.1], 4 * PROBE_FRAMES + 10);
        assert_eq!((g.choice().samples, g.choice().lights), (2, 4));
        // The shading pass slows 4×: frames go over budget, and after three
        // in a row the chooser steps down.
        let slow = [2.0, 1.0, 2.0, 0.4];
        run(&mut g, slow, OVER_STREAK as usize + 1);
        let c = g.choice();
        assert!(c.samples < 2 || c.lights < 4, "{c:?}");
        assert!(
            cost(slow, c.samples, c.lights) <= 1e3 / 90.0,
            "{c:?} is still over the budget"
        );
        assert_eq!(g.rechosen, 1);
        // Late means over the budget, not over the headroom.
        assert!(!g.is_late(10.0) && !g.is_late(11.1) && g.is_late(11.2));
    }

    #[test]
    fn one_dominant_light_gets_one_shadow_map_and_no_budget_draws_everything() {
        let mut g = Budget::new(60.0, 8, 1);
        run(&mut g, [1.0, 0.5, 0.3, 0.05], 20);
        assert_eq!(g.choice().lights, 1);
        assert_eq!(g.choice().samples, 8);
        let mut none = Budget::new(0.0, 8, 3);
        assert!(!none.probing());
        assert_eq!(none.next(), (8, 3));
        none.record(8, 3, 1e6);
        assert!(!none.is_late(1e6));
        // A budget nothing fits: the least, (1, 0).
        let mut tight = Budget::new(1000.0, 16, 4);
        run(&mut tight, [5.0, 1.0, 1.0, 0.1], 20);
        assert_eq!((tight.choice().samples, tight.choice().lights), (1, 0));
    }
}
