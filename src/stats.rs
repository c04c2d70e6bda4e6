//! Order statistics shared by every stage (ground level).
//!
//! Two medians, because the stages need two different statistics:
//! - [`median`]: the sample median, the mean of the two middle values for an
//!   even count (what a person computes by hand);
//! - [`high_median`]: the upper middle order statistic, x₍⌊n/2⌋₊₁₎ — always
//!   one of the samples, so a robust fit's residual scale (MAD) or a
//!   settle window's typical frame is a value that was observed.
//!
//! Both sort by [`f64::total_cmp`], so a NaN sorts last instead of
//! panicking; [`median`] ignores non-finite values.

/// The median of the finite values of `v` (mean of the middle two for an
/// even count); `None` when there are none.
pub fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_unstable_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    })
}

/// The upper middle value of `v` (the element of rank ⌊n/2⌋ in ascending
/// order, zero-based), reordering `v` in place in O(n); `None` for an empty
/// slice.
pub fn high_median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable_by(mid, f64::total_cmp).1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(vec![f64::NAN, 1.0, f64::INFINITY, 5.0]), Some(3.0));
        assert_eq!(median(vec![]), None);
        assert_eq!(median(vec![f64::NAN]), None);
    }

    #[test]
    fn high_median_is_a_sample() {
        assert_eq!(high_median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(high_median(&mut [4.0, 1.0, 3.0, 2.0]), Some(3.0));
        assert_eq!(high_median(&mut []), None);
    }

    #[test]
    fn high_median_matches_a_full_sort() {
        let mut r = crate::rng::Rng::new(7);
        for n in 1..40 {
            let v: Vec<f64> = (0..n).map(|_| r.uniform()).collect();
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            assert_eq!(high_median(&mut v.clone()), Some(sorted[n / 2]));
            let brute = if n % 2 == 1 {
                sorted[n / 2]
            } else {
                0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
            };
            assert_eq!(median(v), Some(brute));
        }
    }
}
