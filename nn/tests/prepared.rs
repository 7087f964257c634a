//! `ModuleExt::prepare`: every layer with weights a product packs (Linear, Conv2d) gets
//! its `Prepared` switched on, and the model gives the unprepared model's values to the
//! bit. A new model's are off: a model in training keeps nothing, so its optimiser
//! updates its weights in place.

use humain_autograd::{no_grad, Var};
use humain_kernels::precision::{bf16_matmul_supported, set_matmul_precision, MatmulPrecision};
use humain_nn::*;
use humain_tensor::{DType, Rng};

/// A small CNN with a Linear head: convolutions on the implicit path (3x3 and 1x1), a
/// BatchNorm-fused convolution and a Linear, so that each kind of packing is reached.
fn net() -> ResNet {
    let cfg = ResNetConfig {
        in_channels: 3,
        stem_channels: 16,
        stem_stride: 2,
        stages: vec![(16, 1, 1), (32, 2, 1)],
        out_dim: Some(24),
    };
    ResNet::new(&cfg, &mut Init::f32(5)).unwrap()
}

/// (switched-on Prepared entries, all of them).
fn prepared_count(m: &impl ModuleExt) -> (usize, usize) {
    let (mut on, mut all) = (0, 0);
    let mut f = |_: &str, e: Entry<'_>| {
        if let Entry::Prepared(p) = e {
            all += 1;
            on += usize::from(p.is_on());
        }
    };
    m.visit(&mut Visitor::new(&mut f));
    (on, all)
}

fn bits(t: &Var) -> Vec<u32> {
    t.value().to_vec_f32().iter().map(|v| v.to_bits()).collect()
}

#[test]
fn prepare_switches_every_layer_on_and_unprepare_off() {
    let m = net();
    // conv1, two 3x3 per block (2 blocks), one 1x1 shortcut, the Linear head.
    let layers = 1 + 2 * 2 + 1 + 1;
    assert_eq!(
        prepared_count(&m),
        (0, layers),
        "a new model is not prepared"
    );
    m.prepare();
    assert_eq!(prepared_count(&m), (layers, layers));
    let mut training = 0;
    let mut f = |_: &str, e: Entry<'_>| {
        if let Entry::Mode(md) = e {
            training += usize::from(md.is_training());
        }
    };
    m.visit(&mut Visitor::new(&mut f));
    assert_eq!(training, 0, "prepare leaves layers in train mode");
    m.unprepare();
    assert_eq!(prepared_count(&m), (0, layers));
    assert_eq!(m.prepared_len(), 0, "unprepare kept packings");
    // Prepared entries are neither parameters nor buffers.
    assert_eq!(m.state_dict().len(), net().state_dict().len());
}

/// Prepared and unprepared give the same bits, first call and later ones, and after the
/// weights are replaced (a load) the new weights' values. Under bf16 products on AMX tiles
/// this reads kept packings; elsewhere nothing is packed, and the test says so.
#[test]
fn a_prepared_model_gives_the_unprepared_values() {
    let tiles = bf16_matmul_supported() && humain_kernels::isa() == humain_kernels::Isa::Avx512;
    if tiles {
        set_matmul_precision(MatmulPrecision::Bf16);
    } else {
        eprintln!("no AMX bf16 tiles on this CPU or path: prepared models pack nothing here");
    }
    let x = Var::constant(Rng::new(9).normal_tensor(&[2, 3, 20, 20], 0.0, 1.0, DType::F32));
    let (plain, prepared) = (net(), net());
    plain.eval();
    prepared.prepare();
    let want = bits(&no_grad(|| plain.forward(&x)).unwrap());
    for call in ["first", "second"] {
        let got = bits(&no_grad(|| prepared.forward(&x)).unwrap());
        assert!(
            got == want,
            "{call} call: the prepared model's values differ"
        );
    }
    assert_eq!(
        prepared.prepared_len() > 0,
        tiles,
        "packings kept: {}",
        prepared.prepared_len()
    );
    // New weights for every layer (a checkpoint load): their values, not the kept ones'.
    let other = net();
    for (_, v) in other.named_parameters() {
        v.set_value(v.value().mul_scalar(0.5).unwrap()).unwrap();
    }
    other.eval();
    prepared
        .load_state_dict(&other.state_dict(), LoadOptions::default())
        .unwrap();
    let want = bits(&no_grad(|| other.forward(&x)).unwrap());
    let got = bits(&no_grad(|| prepared.forward(&x)).unwrap());
    assert!(
        got == want,
        "after a load the prepared model gave the old weights' values"
    );
    set_matmul_precision(MatmulPrecision::F32);
}
