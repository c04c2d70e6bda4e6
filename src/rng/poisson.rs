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
//! - B ~ Poisson(r), 0 ≤ r < 1, by sequential-search inversion from
//!   p₀ = e^−r (about 1 + r steps).
//!
//! The tables stop at k = m + 12√m + 16, where the tail is below 10⁻¹⁸ (less
//! than a 53-bit uniform can resolve); the last entry is set to 1.
//! One `exp` and two uniforms a draw, whatever λ, where the plain sequential
//! search ([`Rng::poisson_inversion`]) takes λ + 1 steps.

use std::sync::LazyLock;

use super::Rng;

/// Integer means with a table: 0 … 31 (the fast sensor draws Poisson below 30).
const TABLED: usize = 32;

/// One integer mean's CDF and guide table.
struct Table {
    cdf: Vec<f64>,
    /// guide[j]: the first k with cdf[k] ≥ j / guide.len().
    guide: Vec<u16>,
}

/// The tables for Poisson(m), m < [`TABLED`].
pub struct SmallPoisson {
    tables: Vec<Table>,
}

static TABLES: LazyLock<SmallPoisson> = LazyLock::new(|| SmallPoisson {
    tables: (0..TABLED).map(table).collect(),
});

fn table(m: usize) -> Table {
    let lambda = m as f64;
    let len = (lambda + 12.0 * lambda.sqrt() + 16.0).ceil() as usize;
    let mut cdf = Vec::with_capacity(len);
    let (mut p, mut acc) = ((-lambda).exp(), 0.0);
    for k in 0..len {
        if k > 0 {
            p *= lambda / k as f64;
        }
        acc += p;
        cdf.push(acc.min(1.0));
    }
    if let Some(last) = cdf.last_mut() {
        *last = 1.0;
    }
    let j = cdf.len();
    let mut guide = Vec::with_capacity(j);
    let mut k = 0;
    for i in 0..j {
        let level = i as f64 / j as f64;
        while cdf[k] < level {
            k += 1;
        }
        guide.push(k as u16);
    }
    Table { cdf, guide }
}

impl SmallPoisson {
    /// The tables (built once per process).
    pub fn get() -> &'static SmallPoisson {
        &TABLES
    }

    /// Poisson(λ), exact; λ ≤ 0 (or NaN) gives 0, and a λ beyond the tables
    /// falls back to [`Rng::poisson_inversion`].
    #[inline]
    pub fn sample(&self, lambda: f64, rng: &mut Rng) -> f64 {
        if !(lambda > 0.0) {
            return 0.0;
        }
        let m = lambda as usize;
        let Some(t) = self.tables.get(m) else {
            return rng.poisson_inversion(lambda);
        };
        let u = rng.uniform();
        let j = ((u * t.guide.len() as f64) as usize).min(t.guide.len() - 1);
        let mut k = t.guide[j] as usize;
        // The guide leaves the answer at most a step or two on: take two
        // without branching, then finish (rarely) by a loop. cdf's last entry
        // is 1 > u, so k never passes it.
        k += (t.cdf[k] <= u) as usize;
        k += (t.cdf[k] <= u) as usize;
        while t.cdf[k] <= u {
            k += 1;
        }
        k as f64 + residual(lambda - m as f64, rng)
    }
}

/// Poisson(r) for 0 ≤ r < 1 by inversion: X = #{k : F(k) ≤ u}, counted
/// without branching over k = 0…4 (F from p₀ = e^−r, p_k = p_{k−1}·r/k),
/// then by sequential search in the rare case (P(X ≥ 5) < 0.004) that all
/// five are below u; capped at 30 (P(X ≥ 30) < 10⁻³²).
#[inline]
fn residual(r: f64, rng: &mut Rng) -> f64 {
    let u = rng.uniform();
    let mut p = (-r).exp();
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
        for t in &SmallPoisson::get().tables {
            assert_eq!(*t.cdf.last().unwrap(), 1.0);
            for (j, &g) in t.guide.iter().enumerate() {
                let level = j as f64 / t.guide.len() as f64;
                let g = g as usize;
                assert!(t.cdf[g] >= level && (g == 0 || t.cdf[g - 1] < level), "guide {j}");
            }
        }
    }
}
