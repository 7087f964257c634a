//! The safetensors reader on corrupted bytes: it must return (Ok or a clear Err), never
//! panic or read out of bounds, and whatever it accepts must be self-consistent.

use humain_nn::safetensors::{deserialize, serialize};
use humain_tensor::{DType, Rng, Tensor};
use proptest::prelude::*;
use std::collections::BTreeMap;

fn valid_file() -> Vec<u8> {
    let mut rng = Rng::new(1);
    let mut t = BTreeMap::new();
    t.insert(
        "w".to_string(),
        rng.uniform_tensor(&[3, 2], -1.0, 1.0, DType::F32),
    );
    t.insert(
        "h".to_string(),
        rng.uniform_tensor(&[4], -1.0, 1.0, DType::F16),
    );
    t.insert(
        "b".to_string(),
        rng.uniform_tensor(&[2, 1, 2], -1.0, 1.0, DType::BF16),
    );
    t.insert(
        "x.num_batches_tracked".to_string(),
        Tensor::full(&[], 3.0, DType::F32),
    );
    let mut m = BTreeMap::new();
    m.insert("config".to_string(), "{\"a\": [1, 2]}".to_string());
    serialize(&t, &m).unwrap()
}

fn check(bytes: &[u8]) {
    if let Ok(st) = deserialize(bytes) {
        let total: usize = st
            .tensors
            .values()
            .map(|t| t.numel() * t.dtype().size_in_bytes())
            .sum();
        assert!(total <= bytes.len());
        for t in st.tensors.values() {
            assert_eq!(t.to_vec_f64().len(), t.numel());
        }
    }
}

#[test]
fn the_valid_file_reads() {
    let st = deserialize(&valid_file()).unwrap();
    assert_eq!(st.tensors.len(), 4);
    assert_eq!(st.tensors["x.num_batches_tracked"].to_vec_f64(), [3.0]);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn truncated(cut in 0usize..400) {
        let f = valid_file();
        let cut = cut.min(f.len());
        check(&f[..cut]);
        if cut < f.len() {
            prop_assert!(deserialize(&f[..cut]).is_err());
        }
    }

    #[test]
    fn flipped_bytes(flips in prop::collection::vec((0usize..400, any::<u8>()), 1..6)) {
        let mut f = valid_file();
        let n = f.len();
        for (i, b) in flips {
            f[i % n] ^= b;
        }
        check(&f);
    }

    #[test]
    fn header_length_overwritten(len in any::<u64>()) {
        let mut f = valid_file();
        f[..8].copy_from_slice(&len.to_le_bytes());
        check(&f);
    }

    #[test]
    fn header_bytes_replaced(pos in 8usize..300, junk in prop::collection::vec(any::<u8>(), 1..8)) {
        let mut f = valid_file();
        let n = u64::from_le_bytes(f[..8].try_into().unwrap()) as usize;
        let pos = 8 + (pos - 8) % n;
        for (k, b) in junk.into_iter().enumerate() {
            if pos + k < 8 + n {
                f[pos + k] = b;
            }
        }
        check(&f);
    }

    #[test]
    fn header_digits_changed(pos in 8usize..300, d in 0u8..10) {
        // Digits inside shapes and offsets: the most dangerous edits.
        let mut f = valid_file();
        let n = u64::from_le_bytes(f[..8].try_into().unwrap()) as usize;
        let digits: Vec<usize> = (8..8 + n).filter(|&i| f[i].is_ascii_digit()).collect();
        let i = digits[(pos - 8) % digits.len()];
        f[i] = b'0' + d;
        check(&f);
    }

    #[test]
    fn random_bytes(b in prop::collection::vec(any::<u8>(), 0..64), len in 0u64..64) {
        let mut f = len.to_le_bytes().to_vec();
        f.extend(b);
        check(&f);
    }
}
