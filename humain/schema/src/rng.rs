//! The world's deterministic random number generator (xoshiro256**, seeded by chained
//! splitmix64, on the core in `humain_kernels::rng`) and its seed derivation.
//!
//! The world must produce the same bytes for the same seed on every platform and every
//! version of our dependencies, so it uses its own generator rather than a crate whose
//! streams may change between releases.

pub use humain_kernels::rng::splitmix64;
use humain_kernels::rng::Xoshiro256;

/// Derives a sub-seed from a seed and a sequence of tags (e.g. split, episode index).
pub fn derive_seed(seed: u64, tags: &[u64]) -> u64 {
    let mut h = splitmix64(seed ^ 0x5A17_D0C5_u64);
    for &t in tags {
        h = splitmix64(h ^ splitmix64(t.wrapping_add(0x1234_5678)));
    }
    h
}

#[derive(Clone, Debug)]
pub struct Rng {
    core: Xoshiro256,
}

impl Rng {
    /// Seeded by chaining splitmix64 (each state word the mix of the one before), the
    /// world's seeding since its first datasets.
    pub fn new(seed: u64) -> Rng {
        let mut x = seed;
        let s = std::array::from_fn(|_| {
            x = splitmix64(x);
            x
        });
        Rng {
            core: Xoshiro256::from_state(s),
        }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.core.next_u64()
    }

    /// Uniform in [0, 1).
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }

    /// Uniform integer in [0, n); n must be > 0.
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() >> 11) % n as u64) as usize
    }

    pub fn chance(&mut self, p: f32) -> bool {
        self.f32() < p
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = (self.f32() + 1e-7).min(1.0);
        let u2 = self.f32();
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }

    /// Fisher-Yates shuffle.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stream_is_the_one_datasets_were_made_with() {
        // Computed outside Rust from the definition (chained splitmix64 seeding, then
        // xoshiro256**): a change here changes every generated dataset.
        let mut r = Rng::new(42);
        let got: Vec<u64> = (0..3).map(|_| r.next_u64()).collect();
        assert_eq!(
            got,
            [
                0x5c89_61e1_f205_5d33,
                0xe182_e8e8_4846_6886,
                0x9f73_1365_0e29_0a18
            ]
        );
    }
    #[test]
    fn rng_is_reproducible_and_uniform() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let mut sum = 0.0;
        for _ in 0..10_000 {
            let x = a.f32();
            assert_eq!(x, b.f32());
            assert!((0.0..1.0).contains(&x));
            sum += x as f64;
        }
        assert!((sum / 10_000.0 - 0.5).abs() < 0.02);
    }
}
