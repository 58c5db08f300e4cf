//! Each run's own random generator: ChaCha8 seeded from the run's identity.
//!
//! `docs/design.md` ("Determinism"): the seed is
//! `k = splitmix64` folded over (experiment seed, domain name, method name,
//! replicate number), names rather than indices so adding a method never
//! renumbers the others; a uniform draw is `(next_u64 >> 11) * 2^-53`. The
//! generator's whole state is (seed, word position), which
//! [`RunRng::state`] exposes for checkpoints.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// One splitmix64 step (Steele, Lea, Flood 2014): the mixing function of the seed fold.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Folds a value into the state: `splitmix64(state ^ value)`.
fn fold(state: u64, value: u64) -> u64 {
    splitmix64(state ^ value)
}

/// Folds a name: its length, then each byte.
fn fold_name(mut state: u64, name: &str) -> u64 {
    state = fold(state, name.len() as u64);
    for &b in name.as_bytes() {
        state = fold(state, b as u64);
    }
    state
}

/// The seed k of a run: splitmix64 folded over (experiment seed, domain
/// name, method name, replicate).
pub fn run_seed(experiment_seed: u64, domain: &str, method: &str, replicate: u32) -> u64 {
    let mut k = splitmix64(experiment_seed);
    k = fold_name(k, domain);
    k = fold_name(k, method);
    fold(k, replicate as u64)
}

/// 2^-53, the spacing of the uniform draws.
const UNIT: f64 = 1.0 / (1u64 << 53) as f64;

/// The generator's complete state, for checkpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RngState {
    /// The u64 seed passed to `seed_from_u64`.
    pub seed: u64,
    /// ChaCha's word position (a u128, split for formats without one).
    pub word_pos_hi: u64,
    /// Low half of the word position.
    pub word_pos_lo: u64,
}

/// A run's generator.
#[derive(Debug, Clone)]
pub struct RunRng {
    seed: u64,
    inner: ChaCha8Rng,
}

impl RunRng {
    /// `ChaCha8Rng::seed_from_u64(k)`.
    pub fn new(k: u64) -> RunRng {
        RunRng {
            seed: k,
            inner: ChaCha8Rng::seed_from_u64(k),
        }
    }

    /// Restores a generator from its state.
    pub fn from_state(s: RngState) -> RunRng {
        let mut r = RunRng::new(s.seed);
        r.inner
            .set_word_pos(((s.word_pos_hi as u128) << 64) | s.word_pos_lo as u128);
        r
    }

    /// The current state.
    pub fn state(&self) -> RngState {
        let pos = self.inner.get_word_pos();
        RngState {
            seed: self.seed,
            word_pos_hi: (pos >> 64) as u64,
            word_pos_lo: pos as u64,
        }
    }

    /// u uniform on [0, 1): `(next_u64 >> 11) * 2^-53`.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.inner.next_u64() >> 11) as f64 * UNIT
    }

    /// An integer draw below n: `floor(u * n)` (`docs/spec/neat.md` 5.2).
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        ((self.uniform() * n as f64).floor() as usize).min(n.saturating_sub(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_round_trips_mid_stream() {
        let mut a = RunRng::new(run_seed(1, "dual_task", "MT", 3));
        for _ in 0..1001 {
            a.uniform();
        }
        let mut b = RunRng::from_state(a.state());
        for _ in 0..100 {
            assert_eq!(a.uniform().to_bits(), b.uniform().to_bits());
        }
    }

    #[test]
    fn seeds_differ_by_every_component() {
        let base = run_seed(1, "dual_task", "MT", 0);
        assert_ne!(base, run_seed(2, "dual_task", "MT", 0));
        assert_ne!(base, run_seed(1, "two_rooms", "MT", 0));
        assert_ne!(base, run_seed(1, "dual_task", "2M", 0));
        assert_ne!(base, run_seed(1, "dual_task", "MT", 1));
        // Name boundaries matter: ("ab", "c") != ("a", "bc").
        assert_ne!(run_seed(1, "ab", "c", 0), run_seed(1, "a", "bc", 0));
    }

    #[test]
    fn uniform_is_in_the_unit_interval() {
        let mut r = RunRng::new(7);
        for _ in 0..10_000 {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
        }
        assert!(r.below(5) < 5);
    }
}
