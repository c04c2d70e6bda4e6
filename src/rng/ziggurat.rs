//! Standard normals by the ziggurat method (Marsaglia & Tsang 2000, "The
//! Ziggurat Method for Generating Random Variables", J. Stat. Softw. 5(8)),
//! with the independence fix of Doornik (2005, "An Improved Ziggurat Method
//! to Generate Normal Random Samples"): the layer index and the abscissa come
//! from disjoint bits of one 64-bit draw.
//!
//! The density f(x) = exp(−x²/2) (unnormalised) is covered by n = 256
//! horizontal layers of equal area v: layer 0 is the base strip
//! [0, x₀] × [0, f(r)] with x₀ = v/f(r) (its part beyond r has exactly the
//! tail's area ∫_r^∞ f), and layer i ≥ 1 is [0, x_i] × [f(x_i), f(x_{i+1})],
//! with x₁ = r and x_{i+1} = f⁻¹(v/x_i + f(x_i)), f⁻¹(y) = √(−2 ln y), down to
//! x₂₅₆ = 0. For n = 256, r = 3.6541528853610088 (Marsaglia & Tsang) and
//! v = r·f(r) + ∫_r^∞ f = 4.928673233974658·10⁻³ (with ∫_r^∞ f =
//! √(π/2)·erfc(r/√2)); the recursion then closes the top layer to 10⁻¹³.
//!
//! A draw picks a layer i uniformly and x = U·x_i. If x < x_{i+1} the point
//! lies under the curve whatever its height: accept (≈ 99% of draws). In
//! layer 0 beyond r it samples the tail by Marsaglia's (1964) method
//! (x = −ln U₁ / r, y = −ln U₂ until 2y > x², return r + x). Otherwise it
//! draws the height uniformly in [f(x_i), f(x_{i+1})] and accepts if under
//! f(x). The result is exactly normal up to the tables' rounding. A random
//! sign makes it symmetric.

use std::sync::LazyLock;

use super::Rng;

/// Layers.
const LAYERS: usize = 256;
/// The rightmost layer edge r (Marsaglia & Tsang 2000, n = 256).
const R: f64 = 3.654_152_885_361_009;
/// Area of each layer, v = r·f(r) + ∫_r^∞ exp(−x²/2) dx.
const V: f64 = 4.928_673_233_974_658e-3;

/// The ziggurat's tables: x_i (layer widths) and f(x_i).
pub struct Ziggurat {
    x: [f64; LAYERS + 1],
    f: [f64; LAYERS + 1],
}

fn density(x: f64) -> f64 {
    (-0.5 * x * x).exp()
}

static TABLES: LazyLock<Ziggurat> = LazyLock::new(|| {
    let mut x = [0.0; LAYERS + 1];
    x[0] = V / density(R);
    x[1] = R;
    for i in 1..LAYERS {
        let y = V / x[i] + density(x[i]);
        x[i + 1] = if y < 1.0 { (-2.0 * y.ln()).sqrt() } else { 0.0 };
    }
    x[LAYERS] = 0.0;
    let f = x.map(density);
    Ziggurat { x, f }
});

impl Ziggurat {
    /// The tables (built once per process).
    pub fn get() -> &'static Ziggurat {
        &TABLES
    }

    /// A standard normal draw from `rng`.
    #[inline]
    pub fn sample(&self, rng: &mut Rng) -> f64 {
        // Bits 0–7: the layer; bit 8: the sign; bits 11–63: the abscissa.
        let bits = rng.next_u64();
        let i = (bits & 0xff) as usize;
        let x = abscissa(bits) * self.x[i];
        if x < self.x[i + 1] {
            return with_sign(x, bits);
        }
        self.wedge_or_tail(i, x, bits, rng)
    }

    /// The rare rest of [`Self::sample`] (≈ 1% of draws), out of line so
    /// that the common path stays a few instructions: the wedge test, the
    /// tail, and redraws after a rejection.
    #[cold]
    #[inline(never)]
    fn wedge_or_tail(&self, mut i: usize, mut x: f64, mut bits: u64, rng: &mut Rng) -> f64 {
        loop {
            if i == 0 {
                return with_sign(tail(rng), bits);
            }
            let y = self.f[i] + (self.f[i + 1] - self.f[i]) * rng.uniform();
            if y < density(x) {
                return with_sign(x, bits);
            }
            bits = rng.next_u64();
            i = (bits & 0xff) as usize;
            x = abscissa(bits) * self.x[i];
            if x < self.x[i + 1] {
                return with_sign(x, bits);
            }
        }
    }
}

/// Bits 11–63 as a uniform in [0, 1).
#[inline]
fn abscissa(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// x ≥ 0 with the sign of bit 8 of `bits` (moved into the sign bit).
#[inline]
fn with_sign(x: f64, bits: u64) -> f64 {
    f64::from_bits(x.to_bits() | ((bits & 0x100) << 55))
}

/// The normal tail beyond r (Marsaglia 1964).
#[cold]
fn tail(rng: &mut Rng) -> f64 {
    loop {
        let x = -(1.0 - rng.uniform()).ln() / R;
        let y = -(1.0 - rng.uniform()).ln();
        if 2.0 * y > x * x {
            return R + x;
        }
    }
}

impl Rng {
    /// Standard normal by the ziggurat ([`Ziggurat`]); for hot loops fetch
    /// the tables once with [`Ziggurat::get`] and call [`Ziggurat::sample`].
    pub fn ziggurat_normal(&mut self) -> f64 {
        Ziggurat::get().sample(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layers_have_equal_area_and_close_at_the_top() {
        let z = Ziggurat::get();
        // Base strip: x₀·f(r) = v.
        assert!((z.x[0] * z.f[1] - V).abs() < 1e-15);
        for i in 1..LAYERS {
            let area = z.x[i] * (z.f[i + 1] - z.f[i]);
            assert!((area / V - 1.0).abs() < 1e-11, "layer {i}: {area} against {V}");
            assert!(z.x[i + 1] < z.x[i], "layer edges must shrink");
        }
        assert_eq!(z.f[LAYERS], 1.0);
    }

    #[test]
    fn draws_are_standard_normal_in_moments_and_tails() {
        let mut rng = Rng::new(5);
        let n = 2_000_000;
        let xs: Vec<f64> = (0..n).map(|_| rng.ziggurat_normal()).collect();
        let nf = n as f64;
        let m = xs.iter().sum::<f64>() / nf;
        let m2 = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / nf;
        let m4 = xs.iter().map(|x| (x - m).powi(4)).sum::<f64>() / nf;
        // Standard errors for a normal: mean 1/√n, variance √(2/n), 4th moment √(96/n).
        assert!(m.abs() < 5.0 / nf.sqrt(), "mean {m}");
        assert!((m2 - 1.0).abs() < 5.0 * (2.0 / nf).sqrt(), "variance {m2}");
        assert!((m4 - 3.0).abs() < 5.0 * (96.0 / nf).sqrt(), "4th moment {m4}");
        // P(|Z| > z) = erfc(z/√2): the body, the layers' edges and the tail.
        for (z, p) in [
            (1.0, 0.317_310_507_862_914_15),
            (2.0, 0.045_500_263_896_358_44),
            (3.0, 0.002_699_796_063_260_191_3),
            (R, 2.580_324_876_539_013e-4),
            (4.0, 6.334_248_366_623_993e-5),
        ] {
            let got = xs.iter().filter(|x| x.abs() > z).count() as f64 / nf;
            let se = (p * (1.0 - p) / nf).sqrt();
            assert!((got - p).abs() < 5.0 * se, "P(|Z| > {z}) = {got}, want {p} ± {se}");
        }
        let neg = xs.iter().filter(|&&x| x < 0.0).count() as f64 / nf;
        assert!((neg - 0.5).abs() < 5.0 * (0.25 / nf).sqrt(), "P(Z < 0) = {neg}");
    }
}
