//! The engine's seeded random number generator (xoshiro256**, seeded through splitmix64:
//! the core in `humain_kernels::rng`), so initialisation, shuffling and dropout masks are
//! reproducible without a dependency.

use crate::{DType, Tensor};
use humain_kernels::rng::{splitmix64, Xoshiro256, GOLDEN_GAMMA};

#[derive(Clone, Debug)]
pub struct Rng {
    core: Xoshiro256,
}

impl Rng {
    /// Seeded from splitmix64's stream at `seed` (its first four outputs).
    pub fn new(seed: u64) -> Rng {
        let s = std::array::from_fn(|i| {
            splitmix64(seed.wrapping_add((i as u64).wrapping_mul(GOLDEN_GAMMA)))
        });
        Rng {
            core: Xoshiro256::from_state(s),
        }
    }
    pub fn next_u64(&mut self) -> u64 {
        self.core.next_u64()
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(f64::MIN_POSITIVE);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    /// A uniform integer in 0..n.
    pub fn below(&mut self, n: usize) -> usize {
        (self.uniform() * n as f64) as usize % n.max(1)
    }
    /// Fisher-Yates shuffle.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            v.swap(i, self.below(i + 1));
        }
    }
    pub fn uniform_tensor(&mut self, shape: &[usize], lo: f64, hi: f64, dtype: DType) -> Tensor {
        let v: Vec<f64> = (0..shape.iter().product())
            .map(|_| self.range(lo, hi))
            .collect();
        Tensor::from_f64s(&v, shape, dtype).expect("sizes agree")
    }
    /// A dropout mask: each element `scale` with probability `keep` (in steps of 2^-16),
    /// else 0, from a fresh seed of this generator (so one call after another differ, and
    /// a seeded run repeats). Each element is a function of the seed and its index alone
    /// (`bernoulli_bits`), so the mask is drawn in parallel and the same on any number
    /// of threads.
    pub fn bernoulli_mask(
        &mut self,
        shape: &[usize],
        keep: f64,
        scale: f64,
        dtype: DType,
    ) -> crate::Result<Tensor> {
        let seed = self.next_u64();
        // keep * 2^16 values of 16 bits fall under the threshold.
        let threshold = (keep.clamp(0.0, 1.0) * 65536.0).round() as u32;
        let n: usize = shape.iter().product();
        crate::with_real!(dtype, "bernoulli_mask", T => {
            use humain_kernels::Real;
            let (on, off) = (T::from_f64(scale), T::from_f64(0.0));
            let mask = humain_kernels::par::collect_pieces(n, humain_kernels::par::MIN_PIECE, |start, piece| {
                fill_mask(seed, threshold, on, off, start, piece)
            });
            Tensor::from_vec(mask, shape)
        })
    }
    pub fn normal_tensor(&mut self, shape: &[usize], mean: f64, std: f64, dtype: DType) -> Tensor {
        let v: Vec<f64> = (0..shape.iter().product())
            .map(|_| mean + std * self.normal())
            .collect();
        Tensor::from_f64s(&v, shape, dtype).expect("sizes agree")
    }
}

/// 16 random bits for element `i` of a mask drawn with `seed`: a quarter of word i / 4
/// of splitmix64's stream (a statistically sound one: the output function of xoshiro's own
/// seeding, above), the definition the mask is tested against.
/// Elements start.. of a mask: `on` where the element's 16 bits fall under `threshold`.
/// Four elements per hash word: element i is the (i % 4)-th quarter of word i / 4
/// (`bernoulli_bits`), a piece's first word possibly in part.
fn fill_mask<T: Copy>(
    seed: u64,
    threshold: u32,
    on: T,
    off: T,
    start: usize,
    piece: &mut [std::mem::MaybeUninit<T>],
) {
    let mut word = 0u64;
    for (i, e) in (start..).zip(piece.iter_mut()) {
        if i % 4 == 0 || i == start {
            word = bernoulli_word(seed, i / 4) >> (16 * (i % 4));
        }
        e.write(if (word & 0xFFFF) < threshold as u64 {
            on
        } else {
            off
        });
        word >>= 16;
    }
}

#[cfg(test)]
fn bernoulli_bits(seed: u64, i: usize) -> u32 {
    ((bernoulli_word(seed, i / 4) >> (16 * (i % 4))) & 0xFFFF) as u32
}

/// Word k of a mask's stream: splitmix64's output for counter k + 1.
#[inline]
fn bernoulli_word(seed: u64, k: usize) -> u64 {
    splitmix64(seed.wrapping_add((k as u64).wrapping_mul(GOLDEN_GAMMA)))
}

#[cfg(test)]
mod tests {
    use super::{bernoulli_bits, fill_mask, Rng};
    use crate::DType;

    #[test]
    fn the_stream_is_the_one_checkpoints_were_initialised_with() {
        // Computed outside Rust from the definition (splitmix64's stream at the seed, then
        // xoshiro256**): a change here changes every seeded initialisation.
        let mut r = Rng::new(42);
        let got: Vec<u64> = (0..3).map(|_| r.next_u64()).collect();
        assert_eq!(
            got,
            [
                0x1578_0b2e_0c2e_c716,
                0x6104_d986_6d11_3a7e,
                0xae17_5332_39e4_99a1
            ]
        );
    }

    #[test]
    fn bernoulli_masks_keep_their_share_and_are_functions_of_seed_and_index() {
        let n = 200_003;
        for (keep, scale) in [(0.9, 1.0 / 0.9), (0.5, 2.0), (0.1, 10.0), (1.0, 1.0)] {
            let mut rng = Rng::new(11);
            let seed = rng.clone().next_u64();
            let m = rng
                .bernoulli_mask(&[n], keep, scale, DType::F64)
                .unwrap()
                .to_vec_f64();
            // Exactly the index function, whatever pieces the pool cut it into.
            let t = (keep * 65536.0).round() as u32;
            for (i, &v) in m.iter().enumerate() {
                let want = if bernoulli_bits(seed, i) < t {
                    scale
                } else {
                    0.0
                };
                assert_eq!(v, want, "keep {keep}, element {i}");
            }
            let kept = m.iter().filter(|&&v| v != 0.0).count() as f64 / n as f64;
            assert!((kept - keep).abs() < 0.005, "keep {keep}: kept {kept}");
            // Neighbours (bits of one hash word) are independent: both kept at keep^2.
            let both = m.windows(2).filter(|w| w[0] != 0.0 && w[1] != 0.0).count() as f64;
            assert!(
                (both / (n - 1) as f64 - keep * keep).abs() < 0.005,
                "keep {keep}"
            );
            // The next call draws another mask.
            let again = rng
                .bernoulli_mask(&[n], keep, scale, DType::F64)
                .unwrap()
                .to_vec_f64();
            assert!(keep == 1.0 || again != m);
        }
        // Pieces starting anywhere in a word (the pool cuts them by its thread count):
        // each element still its own quarter.
        for start in 0..9 {
            let mut piece = vec![std::mem::MaybeUninit::<u8>::uninit(); 11];
            fill_mask(5, 30_000, 1u8, 0u8, start, &mut piece);
            // SAFETY (below): fill_mask writes every element of its piece.
            for (j, e) in piece.iter().enumerate() {
                let want = u8::from(bernoulli_bits(5, start + j) < 30_000);
                assert_eq!(
                    unsafe { e.assume_init() },
                    want,
                    "start {start}, element {j}"
                );
            }
        }
        // One seed, the same mask in f32.
        let m64 = Rng::new(3)
            .bernoulli_mask(&[1000], 0.7, 1.0, DType::F64)
            .unwrap();
        let m32 = Rng::new(3)
            .bernoulli_mask(&[1000], 0.7, 1.0, DType::F32)
            .unwrap();
        assert_eq!(m64.to_vec_f64(), m32.to_vec_f64());
    }
}
