//! A small, seeded, splittable random number generator for the simulator.
//!
//! xoshiro256++ (Blackman & Vigna 2018) seeded through SplitMix64. Each frame
//! and each image row gets its own stream (`Rng::stream(seed, a, b)`), so that
//! rendering in parallel is deterministic whatever the thread count.
//!
//! Normals come two ways: [`Rng::normal`] (Box–Muller, one cosine and one
//! logarithm a draw: the reference) and [`Ziggurat`] (a table lookup and a
//! compare for 99% of draws: the simulator's fast sensor). So do exact
//! Poisson draws for small means: [`Rng::poisson`] (Knuth's product method,
//! the reference) and [`SmallPoisson`] (tables, near-constant cost).

mod poisson;
mod ziggurat;

pub use poisson::SmallPoisson;
pub use ziggurat::Ziggurat;

/// xoshiro256++ state.
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
}

fn splitmix(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// A generator from one seed.
    pub fn new(seed: u64) -> Self {
        let mut x = seed;
        Rng {
            s: [splitmix(&mut x), splitmix(&mut x), splitmix(&mut x), splitmix(&mut x)],
        }
    }

    /// An independent stream for (seed, a, b), e.g. (seed, frame, row).
    pub fn stream(seed: u64, a: u64, b: u64) -> Self {
        let mut x = seed ^ a.wrapping_mul(0xD1B5_4A32_D192_ED03) ^ b.wrapping_mul(0xABC9_8388_FB8F_AC03);
        Rng::new(splitmix(&mut x))
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let r = (self.s[0].wrapping_add(self.s[3]))
            .rotate_left(23)
            .wrapping_add(self.s[0]);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        r
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal, by Box–Muller.
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Poisson(λ). Exact (Knuth's product method) for λ < [`POISSON_NORMAL_LIMIT`];
    /// above, the normal approximation N(λ, λ) rounded, whose mean and
    /// variance match to O(1/λ) — far below what any test here can resolve.
    pub fn poisson(&mut self, lambda: f64) -> f64 {
        if lambda <= 0.0 {
            return 0.0;
        }
        if lambda < POISSON_NORMAL_LIMIT {
            let l = (-lambda).exp();
            let mut k = 0.0;
            let mut p = 1.0;
            loop {
                p *= self.uniform();
                if p <= l {
                    return k;
                }
                k += 1.0;
            }
        }
        (lambda + lambda.sqrt() * self.normal()).round().max(0.0)
    }

    /// Poisson(λ), exact, by sequential-search inversion (Devroye 1986,
    /// *Non-Uniform Random Variate Generation*, §X.3.3): one uniform u, then
    /// the smallest k with F(k) > u, F the CDF built term by term from
    /// p₀ = e^−λ and p_k = p_{k−1} · λ/k. Costs O(λ) multiply-adds and one
    /// uniform (Knuth's product method in [`Self::poisson`] draws λ + 1
    /// uniforms), so it is meant for small λ: e^−λ underflows past λ ≈ 700,
    /// and the search stops at λ + 40√λ + 40 (beyond it the tail is below
    /// 10⁻³⁰⁰), so that rounding in F can never make it loop.
    pub fn poisson_inversion(&mut self, lambda: f64) -> f64 {
        if !(lambda > 0.0) {
            return 0.0;
        }
        poisson_by_search(lambda, self.uniform())
    }
}

/// [`Rng::poisson_inversion`] for a given uniform `u` ∈ [0, 1), λ > 0.
fn poisson_by_search(lambda: f64, u: f64) -> f64 {
    let cap = lambda + 40.0 * lambda.sqrt() + 40.0;
    let mut p = (-lambda).exp();
    let (mut k, mut cdf) = (0.0, p);
    while u >= cdf && k < cap {
        k += 1.0;
        p *= lambda / k;
        cdf += p;
    }
    k
}

/// Where [`Rng::poisson`] switches from the exact draw to the normal
/// approximation, in mean counts; the simulator's fast sensor switches at the
/// same place so that both samplers agree in distribution.
pub const POISSON_NORMAL_LIMIT: f64 = 30.0;

#[cfg(test)]
mod tests {
    use super::*;

    fn moments(mut f: impl FnMut() -> f64, n: usize) -> (f64, f64) {
        let xs: Vec<f64> = (0..n).map(|_| f()).collect();
        moments_of(&xs)
    }

    fn moments_of(xs: &[f64]) -> (f64, f64) {
        let n = xs.len();
        let m = xs.iter().sum::<f64>() / n as f64;
        let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64;
        (m, v)
    }

    #[test]
    fn poisson_mean_equals_variance() {
        let mut r = Rng::new(7);
        for lambda in [0.5, 4.0, 29.0, 31.0, 1000.0] {
            let (m, v) = moments(|| r.poisson(lambda), 200_000);
            assert!((m - lambda).abs() < 0.02 * lambda + 0.01, "λ={lambda} mean {m}");
            assert!((v - lambda).abs() < 0.03 * lambda + 0.02, "λ={lambda} var {v}");
        }
    }

    #[test]
    fn inversion_poisson_has_the_poisson_moments_and_mass_at_zero() {
        let mut r = Rng::new(9);
        for lambda in [0.0, 0.3, 2.5, 12.0, 29.9] {
            let n = 200_000;
            let xs: Vec<f64> = (0..n).map(|_| r.poisson_inversion(lambda)).collect();
            let (m, v) = moments_of(&xs);
            // Poisson: mean = variance = λ; the sample mean's SD is √(λ/n),
            // the variance's √((μ₄ − σ⁴)/n) = √((λ + 2λ²)/n): 5 of each.
            let n = n as f64;
            assert!((m - lambda).abs() <= 5.0 * (lambda / n).sqrt(), "λ={lambda} mean {m}");
            assert!(
                (v - lambda).abs() <= 5.0 * ((lambda + 2.0 * lambda * lambda) / n).sqrt(),
                "λ={lambda} var {v}"
            );
            let zeros = xs.iter().filter(|&&x| x == 0.0).count() as f64 / n;
            let p0 = (-lambda).exp();
            assert!(
                (zeros - p0).abs() <= 5.0 * (p0 * (1.0 - p0) / n).sqrt() + 1e-12,
                "λ={lambda} P(0) {zeros} against {p0}"
            );
        }
        assert_eq!(r.poisson_inversion(-1.0), 0.0);
        assert_eq!(r.poisson_inversion(f64::NAN), 0.0);
    }

    #[test]
    fn normal_is_standard_and_streams_are_deterministic() {
        let mut r = Rng::new(1);
        let (m, v) = moments(|| r.normal(), 200_000);
        assert!(m.abs() < 0.01 && (v - 1.0).abs() < 0.01, "{m} {v}");
        let a: Vec<u64> = (0..4).map(|_| Rng::stream(3, 4, 5).next_u64()).collect();
        assert!(a.iter().all(|&x| x == a[0]));
        assert_ne!(Rng::stream(3, 4, 5).next_u64(), Rng::stream(3, 4, 6).next_u64());
    }
}
