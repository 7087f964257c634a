//! The one random-number core of the project: splitmix64 and xoshiro256** (Vigna), no
//! dependency, so every stream is fixed across platforms and dependency releases.
//!
//! Two generators stand on it, each with its own seeding and its own draws: the engine's
//! (`humain_tensor::Rng`: initialisation, shuffling, dropout masks) and the world's
//! (`humain_schema::rng::Rng`: layouts, pedestrians, episodes). Their seedings differ on
//! purpose (each is recorded in datasets and checkpoints made before they shared a core),
//! and both are tested against their streams.

/// The splitmix64 increment (2^64 / golden ratio).
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// One splitmix64 step: the output for state `x` (the state then advances by
/// [`GOLDEN_GAMMA`]). Also a sound 64-bit mixer, used to derive seeds and to draw
/// counter-based bits (element i of a mask from `splitmix64(seed + i * GOLDEN_GAMMA)`).
#[inline]
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(GOLDEN_GAMMA);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// xoshiro256**: 256 bits of state, period 2^256 - 1.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Xoshiro256 {
    s: [u64; 4],
}

impl Xoshiro256 {
    /// From a full state; the all-zero state (the one fixed point) becomes [1, 0, 0, 0].
    pub fn from_state(mut s: [u64; 4]) -> Xoshiro256 {
        if s == [0; 4] {
            s[0] = 1;
        }
        Xoshiro256 { s }
    }

    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let r = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_matches_the_reference_stream() {
        // The first outputs of Vigna's splitmix64.c seeded with 0.
        let mut x = 0u64;
        let mut out = Vec::new();
        for _ in 0..3 {
            out.push(splitmix64(x));
            x = x.wrapping_add(GOLDEN_GAMMA);
        }
        assert_eq!(
            out,
            [
                0xE220_A839_7B1D_CDAF,
                0x6E78_9E6A_A1B9_65F4,
                0x06C4_5D18_8009_454F
            ]
        );
    }

    #[test]
    fn xoshiro256_matches_the_reference_stream() {
        // xoshiro256** from state [1, 2, 3, 4] (the reference implementation's output).
        let mut r = Xoshiro256::from_state([1, 2, 3, 4]);
        let got: Vec<u64> = (0..4).map(|_| r.next_u64()).collect();
        assert_eq!(got, [11520, 0, 1509978240, 1215971899390074240]);
    }

    #[test]
    fn the_zero_state_is_lifted() {
        let mut r = Xoshiro256::from_state([0; 4]);
        assert_ne!((0..4).map(|_| r.next_u64()).collect::<Vec<_>>(), [0; 4]);
    }
}
