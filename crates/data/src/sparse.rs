//! Sparse annotations (SPEC §3): per training image keep `k = max(1, round(r·n))` of
//! its `n` rectangles, chosen once by a generator seeded from the run's seed and the
//! image id, so the same `r` and seed give the same subset in every epoch, every run and
//! every worker order. Validation and test images keep all their rectangles.

use crate::error::{DataError, Result};
use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A stable 64-bit hash (FNV-1a) of a seed and a string, for per-image generators that
/// do not depend on the platform or the standard library's hasher.
pub fn keyed_seed(seed: u64, key: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in seed.to_le_bytes().iter().chain(key.as_bytes()) {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Checks a label ratio is in `(0, 1]`.
pub fn validate_ratio(r: f64) -> Result<()> {
    if r > 0.0 && r <= 1.0 {
        Ok(())
    } else {
        Err(DataError::invalid("label_ratio", format!("{r} is not in (0, 1]")))
    }
}

/// How many of `n` rectangles are kept at ratio `r`.
pub fn keep_count(n: usize, r: f64) -> usize {
    if n == 0 {
        0
    } else {
        ((r * n as f64).round() as usize).clamp(1, n)
    }
}

/// Indices (ascending) of the rectangles kept for image `image_id`.
pub fn sparse_indices(n: usize, r: f64, seed: u64, image_id: &str) -> Vec<usize> {
    let k = keep_count(n, r);
    if k == n {
        return (0..n).collect();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(keyed_seed(seed, image_id));
    let mut idx = sample(&mut rng, n, k).into_vec();
    idx.sort_unstable();
    idx
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn counts() {
        assert_eq!(keep_count(10, 0.3), 3);
        assert_eq!(keep_count(1, 0.3), 1);
        assert_eq!(keep_count(5, 0.3), 2); // round(1.5) = 2
        assert_eq!(keep_count(0, 0.3), 0);
        assert!(
            validate_ratio(0.0).is_err() && validate_ratio(1.5).is_err() && validate_ratio(f64::NAN).is_err()
        );
    }

    #[test]
    fn subsets_differ_by_image_and_seed() {
        let a = sparse_indices(100, 0.3, 7, "img-a");
        assert_eq!(a.len(), 30);
        assert_eq!(a, sparse_indices(100, 0.3, 7, "img-a"));
        assert_ne!(a, sparse_indices(100, 0.3, 7, "img-b"));
        assert_ne!(a, sparse_indices(100, 0.3, 8, "img-a"));
    }

    proptest! {
        #[test]
        fn indices_are_valid(n in 0usize..300, r in 0.01..1.0f64, seed in any::<u64>()) {
            let idx = sparse_indices(n, r, seed, "x");
            prop_assert_eq!(idx.len(), keep_count(n, r));
            prop_assert!(idx.windows(2).all(|w| w[0] < w[1]));
            prop_assert!(idx.iter().all(|&i| i < n));
        }
    }
}
