//! The layers of the navigation baselines (GNM, ViNT, NoMaD): each gradient-checked in f64
//! against its parameters and inputs, and each moved in every parameter by one AdamW step.

mod common;
use common::*;
use humain_autograd::{no_grad, Var};
use humain_nn::*;
use humain_tensor::DType;

const F64: DType = DType::F64;
const F32: DType = DType::F32;

fn names<M: Module>(m: &M) -> Vec<String> {
    m.named_parameters().into_iter().map(|p| p.0).collect()
}

#[test]
fn group_norm_normalises_each_group_and_is_differentiable() {
    let gn = GroupNorm::new(2, 4, &Init::f64(1)).unwrap();
    assert_eq!(names(&gn), ["weight", "bias"]);
    // With the initial affine (ones, zeros), each group of 2 channels x 3 positions has
    // mean 0 and variance 1 (biased, as PyTorch's).
    let x = input(&[2, 4, 3], 5, F64);
    let y = no_grad(|| gn.forward(&Var::constant(x.clone())))
        .unwrap()
        .value()
        .to_vec_f64();
    for group in y.chunks(6) {
        let m = group.iter().sum::<f64>() / 6.0;
        let v = group.iter().map(|a| (a - m).powi(2)).sum::<f64>() / 6.0;
        assert!(
            m.abs() < 1e-12 && (v - 1.0).abs() < 1e-4,
            "mean {m}, var {v}"
        );
    }
    // Non-trivial affine, 1-D and 2-D positions.
    let gn = GroupNorm::new(3, 6, &Init::f64(1)).unwrap();
    gn.weight.set_value(input(&[6], 7, F64)).unwrap();
    gn.bias.set_value(input(&[6], 8, F64)).unwrap();
    gradcheck_module(
        &gn,
        &[input(&[2, 6, 4], 9, F64)],
        |v| gn.forward(&v[0]),
        tol(),
    );
    gradcheck_module(
        &gn,
        &[input(&[2, 6, 2, 2], 10, F64)],
        |v| gn.forward(&v[0]),
        tol(),
    );
    assert!(GroupNorm::new(4, 6, &Init::f64(1)).is_err());
    assert!(gn
        .forward(&Var::constant(input(&[2, 5, 4], 1, F64)))
        .is_err());
    let gn = GroupNorm::new(2, 4, &Init::f32(1)).unwrap();
    one_step_moves_every_parameter(&gn, || {
        weighted_sum(&gn.forward(&Var::constant(input(&[2, 4, 5], 3, F32)))?, 2)
    });
}

#[test]
fn squeeze_excite_gates_channels_and_is_differentiable() {
    let se = SqueezeExcite::new(4, 2, Activation::Silu, &mut Init::f64(1));
    assert_eq!(
        names(&se),
        ["fc1.weight", "fc1.bias", "fc2.weight", "fc2.bias"]
    );
    gradcheck_module(
        &se,
        &[input(&[2, 4, 3, 3], 2, F64)],
        |v| se.forward(&v[0]),
        tol(),
    );
    // The gate is per (image, channel): a channel's positions keep their ratios.
    let x = input(&[1, 4, 2, 2], 3, F64);
    let y = no_grad(|| se.forward(&Var::constant(x.clone())))
        .unwrap()
        .value()
        .to_vec_f64();
    let xv = x.to_vec_f64();
    for c in 0..4 {
        let g: Vec<f64> = (0..4).map(|i| y[c * 4 + i] / xv[c * 4 + i]).collect();
        assert!(
            g.iter()
                .all(|v| (v - g[0]).abs() < 1e-12 && *v > 0.0 && *v < 1.0),
            "{g:?}"
        );
    }
    let se = SqueezeExcite::new(4, 2, Activation::Silu, &mut Init::f32(1));
    one_step_moves_every_parameter(&se, || {
        weighted_sum(
            &se.forward(&Var::constant(input(&[2, 4, 3, 3], 3, F32)))?,
            2,
        )
    });
}

#[test]
fn inverted_residuals_of_both_families_are_differentiable_and_train() {
    let cases = [
        // MobileNetV2: expand 1 (no expand conv), expand 4 with the residual, stride 2.
        InvertedResidualConfig::mobilenet_v2(3, 3, 1, 1),
        InvertedResidualConfig::mobilenet_v2(3, 3, 1, 4),
        InvertedResidualConfig::mobilenet_v2(2, 4, 2, 3),
        // MBConv: 3x3 and 5x5, with squeeze-and-excitation.
        InvertedResidualConfig::mbconv(4, 4, 3, 1, 2),
        InvertedResidualConfig::mbconv(2, 3, 5, 2, 4),
    ];
    for c in cases {
        let b = InvertedResidual::new(&c, &mut Init::f64(1)).unwrap();
        assert_eq!(b.expand.is_some(), c.expand != 1, "{c:?}");
        assert_eq!(b.se.is_some(), c.se_ratio.is_some(), "{c:?}");
        assert_eq!(
            b.has_residual(),
            c.stride == 1 && c.in_channels == c.out_channels
        );
        let x = input(&[2, c.in_channels, 5, 5], 2, F64);
        let y = no_grad(|| b.forward(&Var::constant(x.clone()))).unwrap();
        let side = 5usize.div_ceil(c.stride);
        assert_eq!(y.shape(), [2, c.out_channels, side, side], "{c:?}");
        gradcheck_module(&b, &[x], |v| b.forward(&v[0]), tol());
        let b = InvertedResidual::new(&c, &mut Init::f32(1)).unwrap();
        one_step_moves_every_parameter(&b, || {
            weighted_sum(
                &b.forward(&Var::constant(input(&[2, c.in_channels, 5, 5], 3, F32)))?,
                2,
            )
        });
    }
    let n = names(&InvertedResidual::new(&cases[3], &mut Init::f32(1)).unwrap());
    for want in [
        "expand.conv.weight",
        "depthwise.conv.weight",
        "se.fc1.weight",
        "project.bn.bias",
    ] {
        assert!(n.contains(&want.to_string()), "{want} not in {n:?}");
    }
    let mut bad = cases[0];
    bad.kernel = 4;
    assert!(InvertedResidual::new(&bad, &mut Init::f32(1)).is_err());
}

#[test]
fn conv1d_is_a_1d_correlation_and_is_differentiable() {
    let c = Conv1d::new(2, 3, 3, 1, 1, true, &mut Init::f64(1));
    assert_eq!(c.weight.shape(), [3, 2, 3]);
    assert_eq!(names(&c), ["weight", "bias"]);
    // Against the definition: y[b, o, l] = bias[o] + sum_{c, k} w[o, c, k] x[b, c, l + k - 1].
    let x = input(&[2, 2, 5], 4, F64);
    let y = no_grad(|| c.forward(&Var::constant(x.clone()))).unwrap();
    assert_eq!(y.shape(), [2, 3, 5]);
    let (xv, wv, bv, yv) = (
        x.to_vec_f64(),
        c.weight.value().to_vec_f64(),
        c.bias.as_ref().unwrap().value().to_vec_f64(),
        y.value().to_vec_f64(),
    );
    for b in 0..2 {
        for o in 0..3 {
            for l in 0..5 {
                let mut want = bv[o];
                for ci in 0..2 {
                    for k in 0..3 {
                        let i = l as isize + k as isize - 1;
                        if (0..5).contains(&i) {
                            want += wv[(o * 2 + ci) * 3 + k] * xv[(b * 2 + ci) * 5 + i as usize];
                        }
                    }
                }
                let got = yv[(b * 3 + o) * 5 + l];
                assert!(
                    (got - want).abs() < 1e-12,
                    "({b}, {o}, {l}): {got} vs {want}"
                );
            }
        }
    }
    gradcheck_module(&c, &[x], |v| c.forward(&v[0]), tol());
    let strided = Conv1d::new(2, 2, 4, 2, 1, false, &mut Init::f64(2));
    gradcheck_module(
        &strided,
        &[input(&[1, 2, 6], 5, F64)],
        |v| strided.forward(&v[0]),
        tol(),
    );
    let c = Conv1d::new(2, 3, 3, 1, 1, true, &mut Init::f32(1));
    one_step_moves_every_parameter(&c, || {
        weighted_sum(&c.forward(&Var::constant(input(&[2, 2, 5], 3, F32)))?, 2)
    });
}

#[test]
fn nearest_upsampling_repeats_each_position_and_sums_its_gradient() {
    let x = Var::parameter(input(&[1, 2, 3], 1, F64));
    let y = upsample_nearest1d(&x, 2).unwrap();
    assert_eq!(y.shape(), [1, 2, 6]);
    let (xv, yv) = (x.value().to_vec_f64(), y.value().to_vec_f64());
    for i in 0..6 {
        assert_eq!(yv[2 * i], xv[i]);
        assert_eq!(yv[2 * i + 1], xv[i]);
    }
    humain_autograd::gradcheck::check(|v| upsample_nearest1d(&v[0], 3), &[x.value()], tol())
        .unwrap();
    assert!(upsample_nearest1d(&x, 0).is_err());
}

#[test]
fn the_timestep_embedding_is_sin_then_cos_of_geometric_frequencies() {
    let e = sinusoidal_embedding(&[0.0, 1.0, 7.0], 8, F64).unwrap();
    assert_eq!(e.shape(), [3, 8]);
    let v = e.to_vec_f64();
    assert_eq!(&v[..8], &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
    // Row t = 7: frequencies 1, 10000^(-1/3), 10000^(-2/3), 1e-4.
    for i in 0..4 {
        let f = 10_000f64.powf(-(i as f64) / 3.0);
        assert!((v[16 + i] - (7.0 * f).sin()).abs() < 1e-12);
        assert!((v[20 + i] - (7.0 * f).cos()).abs() < 1e-12);
    }
    assert!(sinusoidal_embedding(&[1.0], 7, F64).is_err());
}

#[test]
fn mish_and_relu6_are_named_activations() {
    for a in [Activation::Mish, Activation::Relu6] {
        assert_eq!(Activation::from_name(a.name()), Some(a));
    }
    let x = Var::constant(humain_tensor::Tensor::from_f64s(&[-1.0, 0.5, 8.0], &[3], F64).unwrap());
    let r6 = Activation::Relu6.forward(&x).unwrap().value().to_vec_f64();
    assert_eq!(r6, [0.0, 0.5, 6.0]);
    let m = Activation::Mish.forward(&x).unwrap().value().to_vec_f64();
    let mish = |v: f64| v * (1.0 + v.exp()).ln().tanh();
    for (got, v) in m.iter().zip([-1.0, 0.5, 8.0]) {
        assert!((got - mish(v)).abs() < 1e-12, "{got} vs {}", mish(v));
    }
}

#[test]
fn mobile_nets_of_both_families_encode_images_and_train() {
    for (act, blocks) in [
        (
            Activation::Relu6,
            vec![
                InvertedResidualConfig::mobilenet_v2(4, 4, 1, 1),
                InvertedResidualConfig::mobilenet_v2(4, 6, 2, 2),
            ],
        ),
        (
            Activation::Silu,
            vec![
                InvertedResidualConfig::mbconv(4, 4, 3, 1, 1),
                InvertedResidualConfig::mbconv(4, 6, 5, 2, 2),
            ],
        ),
    ] {
        let cfg = MobileNetConfig {
            in_channels: 6,
            stem_channels: 4,
            activation: act,
            blocks,
            head_channels: 8,
            out_dim: Some(5),
        };
        let m = MobileNet::new(&cfg, &mut Init::f64(2)).unwrap();
        let x = input(&[2, 6, 8, 8], 4, F64);
        let y = no_grad(|| m.forward(&Var::constant(x.clone()))).unwrap();
        assert_eq!(y.shape(), [2, 5]);
        gradcheck_module(&m, &[x], |v| m.forward(&v[0]), tol());
        let m = MobileNet::new(&cfg, &mut Init::f32(2)).unwrap();
        one_step_moves_every_parameter(&m, || {
            weighted_sum(&m.forward(&Var::constant(input(&[2, 6, 8, 8], 5, F32)))?, 3)
        });
        let n = names(&m);
        for want in [
            "stem.conv.weight",
            "blocks.1.depthwise.conv.weight",
            "head.bn.weight",
            "fc.bias",
        ] {
            assert!(n.contains(&want.to_string()), "{want} not in {n:?}");
        }
        // A block that does not take the previous width is named.
        let mut bad = cfg.clone();
        bad.blocks[1].in_channels = 3;
        let e = MobileNet::new(&bad, &mut Init::f32(2))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("block 1 takes 3 channels"), "{e}");
    }
}
