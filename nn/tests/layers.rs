//! Every layer: gradient checks in f64 (parameters and inputs), shapes and names, and one
//! training step moving every parameter (f32).

mod common;

use common::*;
use humain_autograd::{no_grad, Var};
use humain_nn::*;
use humain_tensor::{Conv2dParams, DType, Tensor};

const F64: DType = DType::F64;
const F32: DType = DType::F32;

fn x(shape: &[usize], seed: u64) -> Tensor {
    input(shape, seed, F64)
}

#[test]
fn linear_gradcheck_names_and_step() {
    let l = Linear::new(3, 4, true, &mut Init::f64(1));
    assert_eq!(l.weight.shape(), [4, 3]);
    let names: Vec<String> = l.named_parameters().into_iter().map(|p| p.0).collect();
    assert_eq!(names, ["weight", "bias"]);
    assert_eq!(l.num_parameters(), 16);
    gradcheck_module(&l, &[x(&[2, 5, 3], 2)], |v| l.forward(&v[0]), tol());
    let l = Linear::new(3, 4, false, &mut Init::f32(1));
    one_step_moves_every_parameter(&l, || {
        weighted_sum(&l.forward(&Var::constant(input(&[2, 3], 3, F32)))?, 4)
    });
}

#[test]
fn linear_init_matches_pytorch_bounds() {
    let l = Linear::new(100, 50, true, &mut Init::f64(9));
    let b = 1.0 / 10.0;
    let w = l.weight.value().to_vec_f64();
    assert!(w.iter().all(|v| v.abs() <= b));
    // uniform(-b, b): variance b^2 / 3
    let var = w.iter().map(|v| v * v).sum::<f64>() / w.len() as f64;
    assert!((var - b * b / 3.0).abs() < 0.1 * b * b / 3.0, "{var}");
    assert!(l
        .bias
        .unwrap()
        .value()
        .to_vec_f64()
        .iter()
        .all(|v| v.abs() <= b));
}

#[test]
fn linear_rejects_wrong_width() {
    let l = Linear::new(3, 4, true, &mut Init::f64(1));
    let e = l
        .forward(&Var::constant(x(&[2, 5], 1)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("linear") && e.contains("[2, 5]"), "{e}");
}

#[test]
fn embedding_and_parameter() {
    let e = Embedding::new(5, 3, &mut Init::f64(1));
    gradcheck_module(&e, &[], |_| e.forward(&[4, 0, 4, 2], &[2, 2]), tol());
    assert!(e.forward(&[5], &[1]).is_err());
    let e = Embedding::new(5, 3, &mut Init::f32(1));
    // Rows never looked up get no gradient, so look all of them up.
    one_step_moves_every_parameter(&e, || weighted_sum(&e.forward(&[0, 1, 2, 3, 4], &[5])?, 1));
    let p = Parameter::trunc_normal(&[1, 4, 8], &mut Init::f64(3));
    let v = p.var().value().to_vec_f64();
    assert!(v.iter().all(|x| x.abs() < 0.02 * 6.0));
    assert!(v.iter().any(|&x| x != 0.0));
}

#[test]
fn layer_norm_gradcheck_and_step() {
    let ln = LayerNorm::new(6, 1e-5, &Init::f64(1));
    // Non-trivial gamma/beta so their gradients are not symmetric.
    ln.weight
        .set_value(x(&[6], 5).add_scalar(1.5).unwrap())
        .unwrap();
    ln.bias.set_value(x(&[6], 6)).unwrap();
    gradcheck_module(&ln, &[x(&[2, 3, 6], 2)], |v| ln.forward(&v[0]), tol());
    let ln = LayerNorm::new(6, 1e-5, &Init::f32(1));
    one_step_moves_every_parameter(&ln, || {
        weighted_sum(&ln.forward(&Var::constant(input(&[4, 6], 3, F32)))?, 2)
    });
}

#[test]
fn activations_and_mlp() {
    for act in [
        Activation::Relu,
        Activation::Silu,
        Activation::Gelu,
        Activation::GeluTanh,
    ] {
        let m = Mlp::new(&[3, 5, 4, 2], act, &mut Init::f64(1));
        gradcheck_module(&m, &[x(&[4, 3], 2)], |v| m.forward(&v[0]), tol());
        assert_eq!(Activation::from_name(act.name()), Some(act));
    }
    let m = Mlp::new(&[3, 5, 4, 2], Activation::Gelu, &mut Init::f64(1));
    let names: Vec<String> = m.named_parameters().into_iter().map(|p| p.0).collect();
    assert_eq!(
        names,
        [
            "fc1.weight",
            "fc1.bias",
            "fc2.weight",
            "fc2.bias",
            "fc3.weight",
            "fc3.bias"
        ]
    );
    let (y, hidden) = m.forward_hidden(&Var::constant(x(&[4, 3], 2))).unwrap();
    assert_eq!(y.shape(), [4, 2]);
    assert_eq!(
        hidden.iter().map(|h| h.shape()[1]).collect::<Vec<_>>(),
        [5, 4]
    );
    // GELU erf vs tanh differ slightly; both match their definitions at a point.
    let v = Var::constant(Tensor::from_f64s(&[1.0], &[1], F64).unwrap());
    let erf = Activation::Gelu
        .forward(&v)
        .unwrap()
        .value()
        .item()
        .unwrap();
    let tanh = Activation::GeluTanh
        .forward(&v)
        .unwrap()
        .value()
        .item()
        .unwrap();
    assert!((erf - 0.841344746).abs() < 1e-8, "{erf}");
    assert!((tanh - 0.841191990).abs() < 1e-8, "{tanh}");
    let m = Mlp::new(&[3, 5, 2], Activation::Silu, &mut Init::f32(1));
    one_step_moves_every_parameter(&m, || {
        weighted_sum(&m.forward(&Var::constant(input(&[4, 3], 3, F32)))?, 2)
    });
}

#[test]
fn dropout_train_and_eval() {
    let d = Dropout::new(0.5, 42);
    let xv = Tensor::ones(&[10000], F64);
    let y = d
        .forward(&Var::constant(xv.clone()))
        .unwrap()
        .value()
        .to_vec_f64();
    let zeros = y.iter().filter(|&&v| v == 0.0).count();
    assert!((4500..5500).contains(&zeros), "{zeros}");
    assert!(y.iter().all(|&v| v == 0.0 || v == 2.0));
    // Mean preserved in expectation.
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    assert!((mean - 1.0).abs() < 0.05);
    // Gradient flows through the kept elements, scaled.
    let xp = Var::parameter(Tensor::ones(&[100], F64));
    let y = d.forward(&xp).unwrap();
    let g = y.sum_all().unwrap().backward().unwrap();
    assert_eq!(g.get(&xp).unwrap().to_vec_f64(), y.value().to_vec_f64());
    d.eval();
    assert!(!d.mode.is_training());
    let y = d.forward(&Var::constant(xv.clone())).unwrap().value();
    assert_eq!(y.to_vec_f64(), xv.to_vec_f64());
    d.train();
    assert!(d.mode.is_training());
}

/// The mask is drawn in the input's dtype: f32 and f64 inputs with one seed drop the same
/// elements and scale the rest alike.
#[test]
fn dropout_masks_agree_across_dtypes() {
    let (a, b) = (Dropout::new(0.3, 7), Dropout::new(0.3, 7));
    let y64 = a
        .forward(&Var::constant(Tensor::ones(&[3, 257], F64)))
        .unwrap();
    let y32 = b
        .forward(&Var::constant(Tensor::ones(
            &[3, 257],
            humain_tensor::DType::F32,
        )))
        .unwrap();
    assert_eq!(y32.value().dtype(), humain_tensor::DType::F32);
    let want: Vec<f64> = y64
        .value()
        .to_vec_f64()
        .iter()
        .map(|&v| v as f32 as f64)
        .collect();
    assert_eq!(y32.value().to_vec_f64(), want);
}

#[test]
fn masked_softmax_matches_composed() {
    let s = x(&[2, 3, 4], 1);
    let mut m = vec![0.0; 2 * 4];
    m[1] = 1.0;
    m[4..8].copy_from_slice(&[1.0; 4]); // batch 1: every key masked
    let mask = Tensor::from_f64s(&m, &[2, 1, 4], F64).unwrap();
    let fused = masked_softmax(&Var::constant(s.clone()), 0.7, Some(&mask))
        .unwrap()
        .value()
        .to_vec_f64();
    let composed = Var::constant(s.clone())
        .mul_scalar(0.7)
        .unwrap()
        .masked_fill(&mask, f64::NEG_INFINITY)
        .unwrap()
        .softmax(-1)
        .unwrap()
        .value()
        .to_vec_f64();
    for (a, b) in fused.iter().zip(&composed) {
        assert!((a - b).abs() < 1e-12, "{a} {b}");
    }
    assert!(fused[12..].iter().all(|&v| v == 0.0));
    // Gradients of the fused op (including the fully masked rows) check out.
    humain_autograd::gradcheck::check(
        |v| masked_softmax(&v[0], 0.7, Some(&mask)),
        &[s],
        Default::default(),
    )
    .unwrap();
}

fn padding_mask() -> Tensor {
    // batch 0: key 2 masked; batch 1: every key masked.
    Tensor::from_f64s(&[0.0, 0.0, 1.0, 1.0, 1.0, 1.0], &[2, 3], F64).unwrap()
}

#[test]
fn attention_self_and_cross_gradcheck_with_masks() {
    let a = MultiHeadAttention::new(4, 4, 2, &mut Init::f64(1)).unwrap();
    let mask = padding_mask();
    gradcheck_module(
        &a,
        &[x(&[2, 3, 4], 2)],
        |v| a.forward(&v[0], None, Some(&mask)),
        tol(),
    );
    gradcheck_module(
        &a,
        &[x(&[2, 3, 4], 3)],
        |v| a.forward(&v[0], None, None),
        tol(),
    );
    let c = MultiHeadAttention::new(4, 6, 2, &mut Init::f64(2)).unwrap();
    gradcheck_module(
        &c,
        &[x(&[2, 2, 4], 4), x(&[2, 3, 6], 5)],
        |v| c.forward(&v[0], Some(&v[1]), Some(&mask)),
        tol(),
    );
    let names: Vec<String> = a.named_parameters().into_iter().map(|p| p.0).collect();
    assert_eq!(names[0], "q.weight");
    assert_eq!(names[7], "o.bias");
}

#[test]
fn attention_fully_masked_row_is_finite_and_masking_works() {
    let a = MultiHeadAttention::new(4, 4, 2, &mut Init::f64(1)).unwrap();
    let xv = Var::parameter(x(&[2, 3, 4], 2));
    let y = a.forward(&xv, None, Some(&padding_mask())).unwrap();
    assert!(y.value().to_vec_f64().iter().all(|v| v.is_finite()));
    // Batch 1's keys are all masked: its outputs are the output bias.
    let b = a.o.bias.as_ref().unwrap().value().to_vec_f64();
    let yv = y.value().to_vec_f64();
    for t in 0..3 {
        for d in 0..4 {
            assert!((yv[12 + t * 4 + d] - b[d]).abs() < 1e-12);
        }
    }
    let g = y.sum_all().unwrap().backward().unwrap();
    assert!(g
        .get(&xv)
        .unwrap()
        .to_vec_f64()
        .iter()
        .all(|v| v.is_finite()));
    // A masked key has no influence: changing it leaves batch 0's output unchanged.
    let mut xs = x(&[2, 3, 4], 2).to_vec_f64();
    let y0 = a
        .forward(
            &Var::constant(x(&[2, 3, 4], 2)),
            None,
            Some(&padding_mask()),
        )
        .unwrap()
        .value()
        .to_vec_f64();
    xs[8] += 5.0; // batch 0, token 2 (masked)
    let x2 = Tensor::from_f64s(&xs, &[2, 3, 4], F64).unwrap();
    let y1 = a
        .forward(&Var::constant(x2), None, Some(&padding_mask()))
        .unwrap()
        .value()
        .to_vec_f64();
    for i in 0..8 {
        assert!((y0[i] - y1[i]).abs() < 1e-12);
    }
    assert!(a
        .forward(&xv, None, Some(&Tensor::zeros(&[2, 4], F64)))
        .is_err());
    assert!(MultiHeadAttention::new(5, 5, 2, &mut Init::f64(1)).is_err());
}

#[test]
fn transformer_blocks_gradcheck_and_step() {
    let cfg = BlockConfig::new(4, 2);
    let b = TransformerBlock::new(&cfg, &mut Init::f64(1)).unwrap();
    let mask = padding_mask();
    gradcheck_module(
        &b,
        &[x(&[2, 3, 4], 2)],
        |v| b.forward(&v[0], Some(&mask)),
        tol(),
    );
    let c = TransformerBlock::new(&BlockConfig::new(4, 2).cross(6), &mut Init::f64(2)).unwrap();
    gradcheck_module(
        &c,
        &[x(&[2, 2, 4], 3), x(&[2, 3, 6], 4)],
        |v| c.forward_cross(&v[0], &v[1], Some(&mask)),
        tol(),
    );
    assert!(c.forward(&Var::constant(x(&[2, 2, 4], 3)), None).is_err());
    let names: Vec<String> = c.named_parameters().into_iter().map(|p| p.0).collect();
    assert!(names.contains(&"norm_ctx.weight".to_string()));
    assert!(names.contains(&"attn.k.weight".to_string()));
    assert!(names.contains(&"mlp.fc2.bias".to_string()));
    let b = TransformerBlock::new(&BlockConfig::new(8, 2).dropout(0.1), &mut Init::f32(1)).unwrap();
    one_step_moves_every_parameter(&b, || {
        weighted_sum(
            &b.forward(&Var::constant(input(&[2, 3, 8], 3, F32)), None)?,
            2,
        )
    });
    let c = TransformerBlock::new(&BlockConfig::new(8, 2).cross(6), &mut Init::f32(1)).unwrap();
    one_step_moves_every_parameter(&c, || {
        let q = Var::constant(input(&[2, 3, 8], 3, F32));
        weighted_sum(
            &c.forward_cross(&q, &Var::constant(input(&[2, 5, 6], 4, F32)), None)?,
            2,
        )
    });
}

#[test]
fn conv2d_gradcheck_stride_padding() {
    let c = Conv2d::new(
        2,
        3,
        3,
        Conv2dParams::stride(2).with_padding(1),
        true,
        &mut Init::f64(1),
    );
    assert_eq!(c.weight.shape(), [3, 2, 3, 3]);
    gradcheck_module(&c, &[x(&[2, 2, 5, 5], 2)], |v| c.forward(&v[0]), tol());
    let y = c.forward(&Var::constant(x(&[2, 2, 5, 5], 2))).unwrap();
    assert_eq!(y.shape(), [2, 3, 3, 3]);
    let c = Conv2d::new(
        2,
        3,
        3,
        Conv2dParams::stride(1).with_padding(1),
        true,
        &mut Init::f32(1),
    );
    one_step_moves_every_parameter(&c, || {
        weighted_sum(&c.forward(&Var::constant(input(&[1, 2, 4, 4], 3, F32)))?, 2)
    });
}

#[test]
fn batch_norm_train_gradcheck_running_stats_and_eval() {
    let bn = BatchNorm2d::new(3, &Init::f64(1));
    bn.weight
        .set_value(x(&[3], 3).add_scalar(1.5).unwrap())
        .unwrap();
    bn.bias.set_value(x(&[3], 4)).unwrap();
    gradcheck_module(&bn, &[x(&[2, 3, 2, 3], 2)], |v| bn.forward(&v[0]), tol());

    let bn = BatchNorm2d::new(2, &Init::f64(1));
    let xv = x(&[3, 2, 2, 2], 7);
    let y = bn.forward(&Var::constant(xv.clone())).unwrap().value();
    // Train output: zero mean and unit (biased) variance per channel.
    let (yv, xs) = (y.to_vec_f64(), xv.to_vec_f64());
    for c in 0..2 {
        let idx: Vec<usize> = (0..3)
            .flat_map(|b| (0..4).map(move |i| b * 8 + c * 4 + i))
            .collect();
        let n = idx.len() as f64;
        let m: f64 = idx.iter().map(|&i| yv[i]).sum::<f64>() / n;
        let v: f64 = idx.iter().map(|&i| yv[i] * yv[i]).sum::<f64>() / n;
        assert!(m.abs() < 1e-12 && (v - 1.0).abs() < 1e-4, "{m} {v}");
        // Running stats: 0.9 * init + 0.1 * batch, unbiased variance.
        let xm: f64 = idx.iter().map(|&i| xs[i]).sum::<f64>() / n;
        let xvar: f64 = idx.iter().map(|&i| (xs[i] - xm).powi(2)).sum::<f64>() / (n - 1.0);
        let rm = bn.running_mean.value().to_vec_f64()[c];
        let rv = bn.running_var.value().to_vec_f64()[c];
        assert!((rm - 0.1 * xm).abs() < 1e-12, "{rm}");
        assert!((rv - (0.9 + 0.1 * xvar)).abs() < 1e-12, "{rv}");
    }
    assert_eq!(bn.num_batches_tracked.value().item().unwrap(), 1.0);
    // Eval: uses running stats, updates nothing, and is an affine map with gradients.
    bn.eval();
    let y = bn
        .forward(&Var::constant(xv.clone()))
        .unwrap()
        .value()
        .to_vec_f64();
    let (rm, rv) = (
        bn.running_mean.value().to_vec_f64(),
        bn.running_var.value().to_vec_f64(),
    );
    for i in 0..xs.len() {
        let c = (i / 4) % 2;
        let want = (xs[i] - rm[c]) / (rv[c] + 1e-5).sqrt();
        assert!((y[i] - want).abs() < 1e-12);
    }
    assert_eq!(bn.num_batches_tracked.value().item().unwrap(), 1.0);
    gradcheck_module(&bn, &[x(&[2, 2, 2, 2], 2)], |v| bn.forward(&v[0]), tol());
    let names: Vec<String> = bn.named_buffers().into_iter().map(|p| p.0).collect();
    assert_eq!(
        names,
        ["running_mean", "running_var", "num_batches_tracked"]
    );
    let bn = BatchNorm2d::new(2, &Init::f32(1));
    one_step_moves_every_parameter(&bn, || {
        weighted_sum(
            &bn.forward(&Var::constant(input(&[2, 2, 3, 3], 3, F32)))?,
            2,
        )
    });
}

/// relu(bn(x) + residual) fused at inference equals the ops composed, bit for bit, in
/// f32 and f64, with and without each part; with a graph it is the composition itself.
#[test]
fn batch_norm_forward_then_equals_the_ops_composed() {
    for dt in [F32, DType::F64] {
        let bn = BatchNorm2d::new(3, &Init::new(2, dt));
        // Non-trivial statistics and affine: one train step on skewed data, then eval.
        let xs = input(&[4, 3, 3, 5], 5, dt);
        bn.forward(&Var::constant(
            xs.mul_scalar(3.0).unwrap().add_scalar(1.0).unwrap(),
        ))
        .unwrap();
        bn.weight.set_value(input(&[3], 6, dt)).unwrap();
        bn.bias.set_value(input(&[3], 7, dt)).unwrap();
        bn.eval();
        let (x, r) = (
            Var::constant(input(&[2, 3, 3, 5], 8, dt)),
            Var::constant(input(&[2, 3, 3, 5], 9, dt)),
        );
        for residual in [None, Some(&r)] {
            for relu in [false, true] {
                let composed = || {
                    let mut y = bn.forward(&x)?;
                    if let Some(r) = residual {
                        y = y.add(r)?;
                    }
                    if relu {
                        y = y.relu()?;
                    }
                    Ok::<_, humain_tensor::Error>(y.value().to_vec_f64())
                };
                let want = no_grad(composed).unwrap();
                let got = no_grad(|| bn.forward_then(&x, residual, relu))
                    .unwrap()
                    .value()
                    .to_vec_f64();
                assert_eq!(
                    got,
                    want,
                    "{dt:?} residual {} relu {relu}",
                    residual.is_some()
                );
                assert!(!relu || got.iter().all(|&v| v >= 0.0));
                // With a graph: the same values through the composed ops.
                let graph = bn.forward_then(&x, residual, relu).unwrap();
                assert_eq!(graph.value().to_vec_f64(), composed().unwrap());
            }
        }
        let bad = Var::constant(input(&[2, 3, 3, 4], 9, dt));
        assert!(no_grad(|| bn.forward_then(&x, Some(&bad), true)).is_err());
        // A broadcast residual is the composed ops' business, in both modes alike.
        let per_channel = Var::constant(input(&[1, 3, 1, 1], 10, dt));
        let want = no_grad(|| bn.forward(&x)?.add(&per_channel)?.relu())
            .unwrap()
            .value()
            .to_vec_f64();
        let got = no_grad(|| bn.forward_then(&x, Some(&per_channel), true)).unwrap();
        assert_eq!(got.value().to_vec_f64(), want);
    }
}

/// relu(bn(conv(x)) + residual) with the BatchNorm applied as the convolution writes its
/// output equals `forward_then` on the convolution's output, bit for bit: on the implicit
/// f32 path (3 x 3 at strides 1 and 2, the 1 x 1 stride-2 shortcut, batch 1 and 2), on the
/// im2col path (dilation 2), in f64 (the composition), and with a graph.
#[test]
fn batch_norm_conv_then_equals_forward_then_on_the_conv() {
    for dt in [F32, DType::F64] {
        for (k, stride, pad, dilation, batch) in [
            // Batch 2 takes the implicit path on a pool of one or two threads, batch 1 on
            // a pool of one (with two, one image is split across them: the im2col path).
            (3, 1, 1, 1, 1),
            (3, 1, 1, 1, 2),
            (3, 2, 1, 1, 2),
            (1, 2, 0, 1, 1),
            (1, 2, 0, 1, 2),
            (3, 1, 2, 2, 1),
        ] {
            let p = Conv2dParams {
                stride: (stride, stride),
                padding: (pad, pad),
                dilation: (dilation, dilation),
                groups: 1,
            };
            let conv = Conv2d::new(4, 5, k, p, false, &mut Init::new(3, dt));
            let bn = BatchNorm2d::new(5, &Init::new(2, dt));
            let skewed = input(&[4, 5, 3, 3], 5, dt)
                .mul_scalar(3.0)
                .unwrap()
                .add_scalar(1.0)
                .unwrap();
            bn.forward(&Var::constant(skewed)).unwrap();
            bn.weight.set_value(input(&[5], 6, dt)).unwrap();
            bn.bias.set_value(input(&[5], 7, dt)).unwrap();
            bn.eval();
            let x = Var::constant(input(&[batch, 4, 9, 8], 8, dt));
            let y_shape = conv.forward(&x).unwrap().shape().to_vec();
            let r = Var::constant(input(&y_shape, 9, dt));
            for residual in [None, Some(&r)] {
                for relu in [false, true] {
                    let want = no_grad(|| bn.forward_then(&conv.forward(&x)?, residual, relu))
                        .unwrap()
                        .value()
                        .to_vec_f64();
                    let got = no_grad(|| bn.conv_then(&conv, &x, residual, relu))
                        .unwrap()
                        .value()
                        .to_vec_f64();
                    assert_eq!(got, want, "{dt:?} k {k} stride {stride} dilation {dilation} batch {batch} residual {} relu {relu}", residual.is_some());
                    // With a graph: the composition with a graph, the same values.
                    let graph = bn.conv_then(&conv, &x, residual, relu).unwrap();
                    let composed = bn
                        .forward_then(&conv.forward(&x).unwrap(), residual, relu)
                        .unwrap();
                    assert_eq!(graph.value().to_vec_f64(), composed.value().to_vec_f64());
                }
            }
            // A residual of the wrong shape is an error, as in the composed ops.
            let bad = Var::constant(input(&[batch, 5, 2, 2], 10, dt));
            assert!(no_grad(|| bn.conv_then(&conv, &x, Some(&bad), true)).is_err());
        }
    }
}

#[test]
fn pooling_layers() {
    let xs = x(&[2, 2, 4, 4], 1);
    humain_autograd::gradcheck::check(
        |v| MaxPool2d::new(2, 2, 0).forward(&v[0]),
        std::slice::from_ref(&xs),
        Default::default(),
    )
    .unwrap();
    humain_autograd::gradcheck::check(
        |v| AvgPool2d::new(3, 1, 1).forward(&v[0]),
        std::slice::from_ref(&xs),
        Default::default(),
    )
    .unwrap();
    let g = GlobalAvgPool2d.forward(&Var::constant(xs)).unwrap();
    assert_eq!(g.shape(), [2, 2]);
}

#[test]
fn basic_block_with_projection_gradcheck_and_step() {
    let b = BasicBlock::new(2, 3, 2, &mut Init::f64(1));
    assert!(b.downsample.is_some());
    gradcheck_module(&b, &[x(&[2, 2, 4, 4], 2)], |v| b.forward(&v[0]), tol());
    let names: Vec<String> = b.named_parameters().into_iter().map(|p| p.0).collect();
    assert!(names.contains(&"downsample.0.weight".to_string()));
    assert!(names.contains(&"downsample.1.bias".to_string()));
    let plain = BasicBlock::new(3, 3, 1, &mut Init::f64(1));
    assert!(plain.downsample.is_none());
    let b = BasicBlock::new(2, 3, 2, &mut Init::f32(1));
    one_step_moves_every_parameter(&b, || {
        weighted_sum(&b.forward(&Var::constant(input(&[2, 2, 4, 4], 3, F32)))?, 2)
    });
}

/// A four-stage ResNet-18-style net (the shape of the student's CNN), `out_dim` wide.
fn four_stage_resnet(out_dim: usize) -> ResNetConfig {
    ResNetConfig {
        in_channels: 3,
        stem_channels: 16,
        stem_stride: 2,
        stages: vec![(16, 1, 1), (32, 2, 1), (64, 2, 1), (128, 2, 1)],
        out_dim: Some(out_dim),
    }
}

#[test]
fn resnet_four_stages_shapes_names_and_step() {
    let cfg = four_stage_resnet(128);
    let r = ResNet::new(&cfg, &mut Init::f32(1)).unwrap();
    let names: Vec<String> = r.named_parameters().into_iter().map(|p| p.0).collect();
    assert_eq!(names[0], "conv1.weight");
    assert!(names.contains(&"layer2.0.downsample.0.weight".to_string()));
    assert!(!names.iter().any(|n| n.starts_with("layer1.0.downsample")));
    assert!(names.contains(&"fc.weight".to_string()));
    assert_eq!(r.get("conv1.weight").unwrap().shape(), [16, 3, 3, 3]);
    let y = no_grad(|| r.forward(&Var::constant(input(&[2, 3, 32, 32], 1, F32)))).unwrap();
    assert_eq!(y.shape(), [2, 128]);
    // A tiny configurable ResNet: gradient check in f64, one step in f32.
    let tiny = ResNetConfig {
        in_channels: 2,
        stem_channels: 2,
        stem_stride: 2,
        stages: vec![(2, 1, 1), (3, 2, 1)],
        out_dim: Some(2),
    };
    let r = ResNet::new(&tiny, &mut Init::f64(2)).unwrap();
    gradcheck_module(&r, &[x(&[2, 2, 6, 6], 3)], |v| r.forward(&v[0]), tol());
    let r = ResNet::new(&tiny, &mut Init::f32(2)).unwrap();
    one_step_moves_every_parameter(&r, || {
        weighted_sum(&r.forward(&Var::constant(input(&[2, 2, 6, 6], 3, F32)))?, 2)
    });
}

fn tiny_vit() -> VitConfig {
    VitConfig {
        image_size: 8,
        patch_size: 4,
        in_channels: 2,
        dim: 4,
        depth: 1,
        heads: 2,
        mlp_ratio: 2,
        num_register_tokens: 2,
        layerscale_init: 0.5,
        eps: 1e-6,
    }
}

#[test]
fn vit_block_and_model_gradcheck_names_and_step() {
    let cfg = tiny_vit();
    let v = Vit::new(&cfg, &mut Init::f64(1)).unwrap();
    gradcheck_module(
        &v.layers[0],
        &[x(&[2, 3, 4], 2)],
        |i| v.layers[0].forward(&i[0]),
        tol(),
    );
    gradcheck_module(&v, &[x(&[1, 2, 8, 8], 3)], |i| v.forward(&i[0]), tol());
    let y = v.forward(&Var::constant(x(&[2, 2, 8, 8], 3))).unwrap();
    assert_eq!(y.shape(), [2, cfg.num_tokens(), 4]);
    assert_eq!(cfg.num_tokens(), 1 + 2 + 4);
    let names: Vec<String> = v.named_parameters().into_iter().map(|p| p.0).collect();
    for n in [
        "embeddings.cls_token",
        "embeddings.register_tokens",
        "embeddings.position_embeddings",
        "embeddings.patch_embeddings.projection.weight",
        "encoder.layer.0.norm1.weight",
        "encoder.layer.0.attention.attention.query.weight",
        "encoder.layer.0.attention.attention.value.bias",
        "encoder.layer.0.attention.output.dense.weight",
        "encoder.layer.0.layer_scale1.lambda1",
        "encoder.layer.0.mlp.fc1.weight",
        "encoder.layer.0.layer_scale2.lambda1",
        "layernorm.bias",
    ] {
        assert!(names.contains(&n.to_string()), "{n} missing from {names:?}");
    }
    assert_eq!(
        v.get("embeddings.position_embeddings").unwrap().shape(),
        [1, 5, 4]
    );
    // 96 px in patches of 16: 36 patches, the CLS token and 4 registers.
    let t = VitConfig {
        image_size: 96,
        patch_size: 16,
        num_register_tokens: 4,
        ..tiny_vit()
    };
    assert_eq!(t.num_tokens(), 41);
    let v = Vit::new(&cfg, &mut Init::f32(1)).unwrap();
    one_step_moves_every_parameter(&v, || {
        weighted_sum(&v.forward(&Var::constant(input(&[2, 2, 8, 8], 3, F32)))?, 2)
    });
    assert!(v
        .forward(&Var::constant(input(&[1, 2, 12, 12], 3, F32)))
        .is_err());
}

#[test]
fn freezing_stops_gradients_and_counts() {
    let m = Mlp::new(&[3, 4, 2], Activation::Relu, &mut Init::f64(1));
    assert_eq!(m.num_parameters(), 3 * 4 + 4 + 4 * 2 + 2);
    m.layers[0].freeze();
    assert_eq!(m.num_trainable_parameters(), 4 * 2 + 2);
    let xin = Var::parameter(x(&[2, 3], 1));
    let g = m
        .forward(&xin)
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    assert!(g.get(&m.layers[0].weight).is_none());
    assert!(g.get(&m.layers[1].weight).is_some());
    assert!(g.get(&xin).is_some());
    // Whole model frozen and a constant input: nothing is recorded at all.
    m.freeze();
    let y = m.forward(&Var::constant(x(&[2, 3], 1))).unwrap();
    assert!(!y.requires_grad() && !y.has_graph());
    m.unfreeze();
    assert_eq!(m.num_trainable_parameters(), m.num_parameters());
}

#[test]
fn train_eval_reaches_nested_layers() {
    let r = ResNet::new(&four_stage_resnet(8), &mut Init::f32(1)).unwrap();
    r.eval();
    assert!(!r.layers[3][0]
        .downsample
        .as_ref()
        .unwrap()
        .1
        .mode
        .is_training());
    r.train();
    assert!(r.layers[3][0].bn2.mode.is_training());
}

#[test]
fn fused_batch_norm_matches_composed() {
    use humain_nn::batch_norm::{batch_norm_train, batch_norm_train_composed};
    let xs = x(&[3, 2, 3, 2], 11)
        .mul_scalar(3.0)
        .unwrap()
        .add_scalar(1.0)
        .unwrap();
    let run = |fused: bool| {
        let xv = Var::parameter(xs.clone());
        let w = Var::parameter(x(&[2], 12).add_scalar(1.5).unwrap());
        let b = Var::parameter(x(&[2], 13));
        let (y, mean, var) = if fused {
            batch_norm_train(&xv, &w, &b, 1e-5).unwrap()
        } else {
            let (y, m, v) = batch_norm_train_composed(&xv, &w, &b, 1e-5).unwrap();
            (
                y,
                m.value().reshape(&[2]).unwrap(),
                v.value().reshape(&[2]).unwrap(),
            )
        };
        let g = weighted_sum(&y, 14).unwrap().backward().unwrap();
        let mut out = vec![y.value().to_vec_f64(), mean.to_vec_f64(), var.to_vec_f64()];
        for p in [&xv, &w, &b] {
            out.push(g.get(p).unwrap().to_vec_f64());
        }
        out
    };
    let (f, c) = (run(true), run(false));
    for (a, b) in f.iter().zip(&c) {
        for (u, v) in a.iter().zip(b) {
            assert!((u - v).abs() < 1e-10, "{u} vs {v}");
        }
    }
}

/// The f32 path (sums in f32 lanes per row, rows in f64) against the f64 one, on planes
/// as large as the student's first stage (48 x 48) and an offset mean.
#[test]
fn fused_batch_norm_f32_matches_f64() {
    use humain_nn::batch_norm::batch_norm_train;
    let xs = x(&[3, 2, 48, 47], 21).add_scalar(2.0).unwrap();
    let run = |dt: DType| {
        let xv = Var::parameter(xs.to_dtype(dt));
        let w = Var::parameter(x(&[2], 22).add_scalar(1.5).unwrap().to_dtype(dt));
        let b = Var::parameter(x(&[2], 23).to_dtype(dt));
        let (y, mean, var) = batch_norm_train(&xv, &w, &b, 1e-5).unwrap();
        let g = weighted_sum(&y, 24).unwrap().backward().unwrap();
        let mut out = vec![y.value().to_vec_f64(), mean.to_vec_f64(), var.to_vec_f64()];
        for p in [&xv, &w, &b] {
            out.push(g.get(p).unwrap().to_vec_f64());
        }
        out
    };
    let (f32s, f64s) = (run(F32), run(F64));
    for (what, (a, b)) in ["y", "mean", "var", "dx", "dw", "db"]
        .iter()
        .zip(f32s.iter().zip(&f64s))
    {
        let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let worst = a
            .iter()
            .zip(b)
            .fold(0.0f64, |m, (u, v)| m.max((u - v).abs()));
        assert!(worst <= 1e-5 * scale, "{what}: {worst} at scale {scale}");
    }
}

#[test]
fn modules_are_send_and_sync_and_compose() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<ResNet>();
    assert_send_sync::<TransformerBlock>();
    assert_send_sync::<Vit>();
    assert_send_sync::<AdamW>();
    // Vec<M> is a ModuleList and Box<dyn Module> a module.
    let blocks: Vec<Linear> = (0..2)
        .map(|i| Linear::new(2, 2, true, &mut Init::f64(i)))
        .collect();
    let names: Vec<String> = blocks.named_parameters().into_iter().map(|p| p.0).collect();
    assert_eq!(names, ["0.weight", "0.bias", "1.weight", "1.bias"]);
    let boxed: Box<dyn Module> = Box::new(LayerNorm::new(3, 1e-5, &Init::f64(0)));
    assert_eq!(boxed.num_parameters(), 6);
}
