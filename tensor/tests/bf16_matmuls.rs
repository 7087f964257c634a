//! Tensor ops under bf16 matmuls (`humain_kernels::precision`): the same results as f32 to
//! bf16's precision, through every GEMM-backed op (matmul, convolution forward on both
//! paths, convolution backward), and f64 never rounded. Its own test binary: the precision
//! is process-wide, so one test switches it back and forth.

use humain_kernels::precision::{bf16_matmul_supported, set_matmul_precision, MatmulPrecision};
use humain_tensor::ops::conv::{conv2d_input_grad, conv2d_weight_grad};
use humain_tensor::{Conv2dParams, ConvEpilogue, DType, Prepared, Rng, Tensor};

fn rand(shape: &[usize], seed: u64, dt: DType) -> Tensor {
    Rng::new(seed).uniform_tensor(shape, -1.0, 1.0, dt)
}

/// Runs `f` in f32 and in bf16; returns (largest |difference| / largest |f32 value|,
/// whether anything differed at all).
fn compare(f: impl Fn() -> Tensor) -> (f64, bool) {
    set_matmul_precision(MatmulPrecision::F32);
    let exact = f().to_vec_f64();
    set_matmul_precision(MatmulPrecision::Bf16);
    let rounded = f().to_vec_f64();
    set_matmul_precision(MatmulPrecision::F32);
    let scale = exact.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-30);
    let diff = exact
        .iter()
        .zip(&rounded)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    (diff / scale, exact != rounded)
}

#[test]
fn gemm_backed_ops_agree_with_f32_to_bf16_precision() {
    if !bf16_matmul_supported() || humain_kernels::isa() != humain_kernels::Isa::Avx512 {
        // No AMX, or a lower kernel path forced by HUMAIN_ISA: products stay in f32.
        eprintln!("bf16 tiles not in use on this machine or path: nothing to compare");
        return;
    }
    let dt = DType::F32;
    // (name, the op); every one has K >= 16 so that the tiles take it.
    let x = rand(&[2, 16, 13, 11], 1, dt);
    let w3 = rand(&[24, 16, 3, 3], 2, dt);
    let w1 = rand(&[24, 16, 1, 1], 3, dt);
    let a = rand(&[3, 40, 64], 4, dt);
    let b = rand(&[64, 50], 5, dt);
    let same = Conv2dParams {
        padding: (1, 1),
        ..Conv2dParams::default()
    };
    let down = Conv2dParams {
        stride: (2, 2),
        padding: (1, 1),
        ..Conv2dParams::default()
    };
    let y = x.conv2d(&w3, &same).unwrap();
    let dy = rand(y.shape(), 6, dt);
    let one = rand(&[1, 16, 13, 11], 7, dt);
    type Op<'a> = Box<dyn Fn() -> Tensor + 'a>;
    let cases: Vec<(&str, Op)> = vec![
        ("matmul", Box::new(|| a.matmul(&b).unwrap())),
        (
            "conv 3x3 (offset GEMM, one image per thread)",
            Box::new(|| one.conv2d(&w3, &same).unwrap()),
        ),
        (
            "conv 3x3 batch 2",
            Box::new(|| x.conv2d(&w3, &same).unwrap()),
        ),
        (
            "conv 3x3 stride 2",
            Box::new(|| x.conv2d(&w3, &down).unwrap()),
        ),
        (
            "conv 1x1",
            Box::new(|| x.conv2d(&w1, &Conv2dParams::default()).unwrap()),
        ),
        (
            "conv input grad",
            Box::new(|| conv2d_input_grad(&dy, &w3, x.shape(), &same).unwrap()),
        ),
        (
            "conv weight grad",
            Box::new(|| conv2d_weight_grad(&dy, &x, w3.shape(), &same).unwrap()),
        ),
    ];
    for (name, op) in &cases {
        let (rel, differed) = compare(op);
        // bf16 keeps 8 mantissa bits: each product is off by up to 2^-8 relative, and
        // sums of mixed signs stay within a few times that of the largest output.
        assert!(
            rel < 2e-2,
            "{name}: bf16 differs from f32 by {rel:e} of the largest output"
        );
        assert!(
            differed,
            "{name}: bf16 gave exactly the f32 result: the tiles were not used"
        );
    }
    // A layer's `Prepared` tile packing follows its weight tensor: kept packings give the
    // unprepared result to the bit, and each new tensor of the same shape (a load, an
    // update) its own result, not the kept one's. At least one image per pool thread: the
    // direct tile path, which is where convolutions' packings are kept.
    let few = humain_kernels::gemm::available_threads().clamp(2, 15);
    let x = rand(&[few, 16, 13, 11], 1, dt);
    set_matmul_precision(MatmulPrecision::Bf16);
    let prepared = Prepared::new();
    prepared.set_on(true);
    let bits = |t: Tensor| {
        t.to_vec_f32()
            .iter()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    };
    for seed in 20..26 {
        let w = rand(&[24, 16, 3, 3], seed, dt);
        let plain = bits(x.conv2d(&w, &same).unwrap());
        // The first call packs the weights and keeps them; the second finds them.
        for call in ["first", "second"] {
            let got = bits(x.conv2d_prepared(&w, &same, Some(&prepared)).unwrap());
            assert!(
                got == plain,
                "weights of seed {seed}, {call} call: not conv2d's result"
            );
            assert_eq!(prepared.len(), 1, "seed {seed}: not one packing kept");
        }
        let (rel, differed) = compare(|| x.conv2d(&w, &same).unwrap());
        assert!(
            rel < 2e-2 && differed,
            "new weights (seed {seed}): {rel:e} from f32"
        );
    }
    // The epilogue fused on the tiles (applied as the output is written back) equals the
    // convolution followed by the same arithmetic, bit for bit, on both strides.
    set_matmul_precision(MatmulPrecision::Bf16);
    let scale = rand(&[24], 30, dt).to_vec_f32();
    let shift = rand(&[24], 31, dt).to_vec_f32();
    for (p, label) in [(&same, "stride 1"), (&down, "stride 2")] {
        let plain = x.conv2d(&w3, p).unwrap();
        let residual = rand(plain.shape(), 32, dt).to_vec_f32();
        let epi = ConvEpilogue {
            scale: &scale,
            shift: &shift,
            residual: Some(&residual),
            relu: true,
        };
        let fused = x.conv2d_then(&w3, p, &epi, None).unwrap().to_vec_f32();
        let ohw = plain.shape()[2] * plain.shape()[3];
        for (i, (&v, &f)) in plain.to_vec_f32().iter().zip(&fused).enumerate() {
            let o = (i / ohw) % 24;
            let a = (v * scale[o] + shift[o]) + residual[i];
            let want = if a > 0.0 { a } else { 0.0 };
            assert_eq!(f.to_bits(), want.to_bits(), "{label}: element {i}");
        }
    }
    // A product by a layer's weights (`matmul_weights`, a Linear's W^T view of W [N, K])
    // equals `matmul_bias` bit for bit, on the first call (which packs and keeps W) and
    // later ones (which read the kept packing), batch axes included; and like the
    // convolutions' packings it follows the weight tensor: each new W of the same shape
    // gets its own result, not the kept one's.
    set_matmul_precision(MatmulPrecision::Bf16);
    let prepared = Prepared::new();
    prepared.set_on(true);
    let tokens = rand(&[2, 40, 64], 40, dt);
    let bias = rand(&[48], 41, dt);
    for seed in 42..48 {
        let w = rand(&[48, 64], seed, dt);
        let wt = w.transpose(0, 1).unwrap();
        let plain = tokens.matmul_bias(&wt, &bias).unwrap().to_vec_f32();
        for call in ["first", "second"] {
            let kept = tokens
                .matmul_weights(&wt, Some(&bias), Some(&prepared))
                .unwrap()
                .to_vec_f32();
            let same = plain
                .iter()
                .zip(&kept)
                .all(|(p, k)| p.to_bits() == k.to_bits());
            assert!(
                same,
                "weights of seed {seed}, {call} call: not matmul_bias's result"
            );
        }
        assert_eq!(prepared.len(), 1, "seed {seed}: not one packing kept");
        let (rel, differed) = compare(|| tokens.matmul_weights(&wt, None, None).unwrap());
        assert!(
            rel < 2e-2 && differed,
            "matmul_weights without a bias: {rel:e}"
        );
    }
    set_matmul_precision(MatmulPrecision::F32);
    // f64 (what gradient checks use) is never rounded.
    let a64 = rand(&[40, 64], 8, DType::F64);
    let b64 = rand(&[64, 50], 9, DType::F64);
    let (rel, differed) = compare(|| a64.matmul(&b64).unwrap());
    assert!(!differed && rel == 0.0, "f64 matmul changed under bf16");
}
