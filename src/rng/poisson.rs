//! Exact Poisson draws for small means at a near-constant cost.
//!
//! Poisson variables add: if A ~ Poisson(m) and B ~ Poisson(r) are
//! independent, A + B ~ Poisson(m + r). So for λ = m + r, m = ⌊λ⌋:
//! - A ~ Poisson(m) comes from a table per integer mean m < [`TABLED`]: its
//!   CDF F_m, with a guide table (Chen & Asau 1974, "On generating random
//!   variates from an empirical distribution", AIIE Trans. 6(2)) that maps a
//!   uniform u straight to the first k with F_m(k) ≥ ⌊u·J⌋/J, from where a
//!   short search finds the smallest k with F_m(k) > u — inversion, exact,
//!   in about two compares;
//! - B ~ Poisson(r), 0 ≤ r < 1, by inversion from p₀ = e^−r, counting
//!   without branches how many of F(0) … F(4) lie at or below a uniform
//!   (P(B ≥ 5) < 0.004; beyond, a sequential search). e^−r comes from a
//!   table of e^−j/256 times a degree-5 Taylor polynomial of e^−δ,
//!   δ = r − j/256 < 1/256, whose remainder δ⁶/6! < 3·10⁻¹⁸ is below double
//!   precision.
//!
//! The tables stop at k = m + 12√m + 16, where the tail is below 10⁻¹⁸ (less
//! than a 53-bit uniform can resolve); the last entry is set to 1. Two
//! uniforms and a few table lookups a draw, whatever λ, where the plain
//! sequential search ([`Rng::poisson_inversion`]) takes λ + 1 steps and
//! Knuth's method λ + 1 uniforms.

use std::sync::LazyLock;

use super::Rng;

/// Integer means with a table: 0 … 31 (the fast sensor draws Poisson below 30).
const TABLED: usize = 32;

/// Steps of the e^−r table over [0, 1].
const EXP_STEPS: usize = 256;

/// The tables for Poisson(m), m < [`TABLED`], one after another.
pub struct SmallPoisson {
    /// Every mean's CDF, concatenated.
    cdf: Vec<f64>,
    /// Every mean's guide table, concatenated: guide entry j of mean m is
    /// the index (into `cdf`) of the first k with F_m(k) ≥ j / J_m.
    guide: Vec<u32>,
    /// Per mean: (start of its guide table, J_m).
    spans: Vec<(usize, usize)>,
    /// e^−j/256, j = 0…256.
    exp_steps: Vec<f64>,
}

static TABLES: LazyLock<SmallPoisson> = LazyLock::new(|| {
    let (mut cdf, mut guide, mut spans) = (Vec::new(), Vec::new(), Vec::new());
    for m in 0..TABLED {
        let lambda = m as f64;
        let len = (lambda + 12.0 * lambda.sqrt() + 16.0).ceil() as usize;
        let start = cdf.len();
        let (mut p, mut acc) = ((-lambda).exp(), 0.0);
        for k in 0..len {
            if k > 0 {
                p *= lambda / k as f64;
            }
            acc += p;
            cdf.push(f64::min(acc, 1.0));
        }
        cdf[start + len - 1] = 1.0;
        spans.push((guide.len(), len));
        let mut k = start;
        for j in 0..len {
            let level = j as f64 / len as f64;
            while cdf[k] < level {
                k += 1;
            }
            guide.push(k as u32);
        }
    }
    let exp_steps = (0..=EXP_STEPS)
        .map(|j| (-(j as f64) / EXP_STEPS as f64).exp())
        .collect();
    SmallPoisson {
        cdf,
        guide,
        spans,
        exp_steps,
    }
});

impl SmallPoisson {
    /// The tables (built once per process).
    pub fn get() -> &'static SmallPoisson {
        &TABLES
    }

    /// Poisson(λ), exact; λ ≤ 0 (or NaN) gives 0.
    #[inline]
    pub fn sample(&self, lambda: f64, rng: &mut Rng) -> f64 {
        if !(lambda > 0.0) {
            return 0.0;
        }
        let u = rng.uniform();
        self.from_uniforms(lambda, u, rng.uniform())
    }

    /// Poisson(λ) as a function of two independent uniforms in [0, 1): `u`
    /// inverts Poisson(⌊λ⌋), `v` the fraction's Poisson(λ − ⌊λ⌋). So a
    /// caller can draw the uniforms of many samples first and then run the
    /// table lookups, which no longer wait on the generator, back to back.
    /// λ ≤ 0 (or NaN) gives 0; a λ beyond the tables is inverted from `u`
    /// alone by sequential search ([`Rng::poisson_inversion`]).
    #[inline]
    pub fn from_uniforms(&self, lambda: f64, u: f64, v: f64) -> f64 {
        if !(lambda > 0.0) {
            return 0.0;
        }
        let m = lambda as usize;
        let Some(&(start, len)) = self.spans.get(m) else {
            return super::poisson_by_search(lambda, u);
        };
        // u < 1, so the product truncates below len; the min is a guard.
        let j = ((u * len as f64) as u32 as usize).min(len - 1);
        let mut k = self.guide[start + j] as usize;
        // The guide leaves the answer at most a step or two on: take two
        // without branching, then finish (rarely) by a loop. Each CDF ends
        // in 1 > u, so k never passes its own table.
        k += (self.cdf[k] <= u) as usize;
        k += (self.cdf[k] <= u) as usize;
        while self.cdf[k] <= u {
            k += 1;
        }
        // The guide's first entry is the table's start (F ≥ 0 there).
        let first = self.guide[start] as usize;
        (k - first) as f64 + self.residual(lambda - m as f64, v)
    }

    /// e^−r for 0 ≤ r ≤ 1 (the module docs).
    #[inline]
    fn exp_neg(&self, r: f64) -> f64 {
        let j = ((r * EXP_STEPS as f64) as u32 as usize).min(EXP_STEPS);
        let d = r - j as f64 / EXP_STEPS as f64;
        let poly = 1.0 + d * (-1.0 + d * (0.5 + d * (-1.0 / 6.0 + d * (1.0 / 24.0 - d / 120.0))));
        self.exp_steps[j] * poly
    }

    /// Poisson(r) for 0 ≤ r < 1 (the module docs); capped at 30
    /// (P(X ≥ 30) < 10⁻³²).
    #[inline]
    fn residual(&self, r: f64, u: f64) -> f64 {
        let mut p = self.exp_neg(r);
        let mut cdf = p;
        let mut k = 0u32;
        for inv in [1.0, 0.5, 1.0 / 3.0, 0.25, 0.2] {
            k += (u >= cdf) as u32;
            p *= r * inv;
            cdf += p;
        }
        if k < 5 {
            return k as f64;
        }
        // Here cdf = F(5) and p = p₅.
        let mut k = 5.0;
        while u >= cdf && k < 30.0 {
            k += 1.0;
            p *= r / k;
            cdf += p;
        }
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ln k!.
    fn ln_factorial(k: usize) -> f64 {
        (1..=k).map(|i| (i as f64).ln()).sum()
    }

    #[test]
    fn draws_have_the_poisson_probabilities() {
        // Each k's frequency against its probability e^−λ λ^k / k!, within 5
        // standard errors √(p(1−p)/n) (two-sided 5.7·10⁻⁷ each, so under
        // 10⁻⁴ over the ~200 checks), for means across the tables' range,
        // one on an integer and one beyond the tables.
        let sp = SmallPoisson::get();
        let mut rng = Rng::new(21);
        let n = 400_000;
        for lambda in [0.3, 1.0, 5.5, 17.25, 29.9, 40.0] {
            let mut counts = vec![0usize; 200];
            for _ in 0..n {
                counts[(sp.sample(lambda, &mut rng) as usize).min(199)] += 1;
            }
            for (k, &c) in counts.iter().enumerate().take(150) {
                let p = (k as f64 * f64::ln(lambda) - lambda - ln_factorial(k)).exp();
                let se = (p * (1.0 - p) / n as f64).sqrt();
                let got = c as f64 / n as f64;
                assert!(
                    (got - p).abs() <= 5.0 * se + 1e-12,
                    "λ={lambda} k={k}: {got} against {p}"
                );
            }
        }
        assert_eq!(sp.sample(0.0, &mut rng), 0.0);
        assert_eq!(sp.sample(f64::NAN, &mut rng), 0.0);
    }

    #[test]
    fn guide_tables_point_at_or_before_the_answer() {
        let sp = SmallPoisson::get();
        for &(start, len) in &sp.spans {
            let first = sp.guide[start] as usize;
            let cdf = &sp.cdf[first..first + len];
            assert_eq!(cdf[len - 1], 1.0);
            for j in 0..len {
                let level = j as f64 / len as f64;
                let g = sp.guide[start + j] as usize - first;
                assert!(cdf[g] >= level && (g == 0 || cdf[g - 1] < level), "guide {j}");
            }
        }
    }

    #[test]
    fn the_exp_table_is_exp_to_rounding() {
        let sp = SmallPoisson::get();
        for i in 0..=10_000 {
            let r = i as f64 / 10_000.0;
            let (got, want) = (sp.exp_neg(r), (-r).exp());
            assert!((got / want - 1.0).abs() < 1e-15, "e^-{r}: {got} against {want}");
        }
    }
}
