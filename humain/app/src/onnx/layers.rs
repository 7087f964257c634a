//! Our layers as ONNX nodes, each written from the module's own weights and settings (not
//! from a trace), computing what the layer's eval-mode `forward` computes.
//!
//! B batch, T tokens, D width, h heads, dh = D / h, C channels.

use super::graph::Graph;
use super::proto::Attr;
use crate::{Error, Result};
use humain_nn::{
    Activation, BasicBlock, BatchNorm2d, Conv2d, LayerNorm, Linear, Mlp, MultiHeadAttention,
    ResNet, TransformerBlock,
};

/// x [.., in] -> x W^T + b [.., out]. MatMul rather than Gemm: MatMul takes any rank.
pub fn linear(g: &mut Graph, scope: &str, l: &Linear, x: &str) -> String {
    let w = l.weight.value(); // [out, in]
    let (o, i) = (w.shape()[0], w.shape()[1]);
    let v = w.to_vec_f32();
    let mut wt = vec![0f32; o * i]; // [in, out]
    for r in 0..o {
        for c in 0..i {
            wt[c * o + r] = v[r * i + c];
        }
    }
    let wt = g.weight(&format!("{scope}.weight_t"), &[i, o], &wt);
    let y = g.op(scope, "MatMul", &[x, &wt], &[]);
    match &l.bias {
        Some(b) => {
            let b = g.tensor(&format!("{scope}.bias"), &b.value());
            g.op(scope, "Add", &[&y, &b], &[])
        }
        None => y,
    }
}

/// The activations our models use between layers.
pub fn activation(g: &mut Graph, scope: &str, act: Activation, x: &str) -> Result<String> {
    Ok(match act {
        Activation::Relu => g.op(scope, "Relu", &[x], &[]),
        Activation::Identity => x.to_string(),
        Activation::Silu => {
            let s = g.op(scope, "Sigmoid", &[x], &[]);
            g.op(scope, "Mul", &[x, &s], &[])
        }
        // x * 0.5 * (1 + erf(x / sqrt 2)): opset 17 has no Gelu (20 does); ONNX Runtime
        // fuses this pattern into its Gelu kernel.
        Activation::Gelu => {
            let r2 = g.scalar(&format!("{scope}.sqrt2"), std::f32::consts::SQRT_2);
            let one = g.scalar(&format!("{scope}.one"), 1.0);
            let half = g.scalar(&format!("{scope}.half"), 0.5);
            let d = g.op(scope, "Div", &[x, &r2], &[]);
            let e = g.op(scope, "Erf", &[&d], &[]);
            let p = g.op(scope, "Add", &[&e, &one], &[]);
            let m = g.op(scope, "Mul", &[x, &p], &[]);
            g.op(scope, "Mul", &[&m, &half], &[])
        }
        // 0.5 x (1 + tanh(sqrt(2 / pi) (x + 0.044715 x^3)))
        Activation::GeluTanh => {
            let c = g.scalar(&format!("{scope}.c"), (2.0 / std::f32::consts::PI).sqrt());
            let k = g.scalar(&format!("{scope}.k"), 0.044715);
            let one = g.scalar(&format!("{scope}.one"), 1.0);
            let half = g.scalar(&format!("{scope}.half"), 0.5);
            let x2 = g.op(scope, "Mul", &[x, x], &[]);
            let x3 = g.op(scope, "Mul", &[&x2, x], &[]);
            let kx3 = g.op(scope, "Mul", &[&x3, &k], &[]);
            let inner = g.op(scope, "Add", &[x, &kx3], &[]);
            let scaled = g.op(scope, "Mul", &[&inner, &c], &[]);
            let t = g.op(scope, "Tanh", &[&scaled], &[]);
            let p = g.op(scope, "Add", &[&t, &one], &[]);
            let m = g.op(scope, "Mul", &[x, &p], &[]);
            g.op(scope, "Mul", &[&m, &half], &[])
        }
        other => {
            return Err(Error::invalid(format!(
                "the ONNX export has no {} activation (a layer of {scope})",
                other.name()
            )))
        }
    })
}

/// Linear, activation, ..., Linear (no activation after the last).
pub fn mlp(g: &mut Graph, scope: &str, m: &Mlp, x: &str) -> Result<String> {
    let mut h = x.to_string();
    let n = m.layers.len();
    for (i, l) in m.layers.iter().enumerate() {
        let s = format!("{scope}.fc{}", i + 1);
        h = linear(g, &s, l, &h);
        if i + 1 < n {
            h = activation(g, &s, m.act, &h)?;
        }
    }
    Ok(h)
}

/// Over the last axis (ONNX's LayerNormalization, opset 17).
pub fn layer_norm(g: &mut Graph, scope: &str, ln: &LayerNorm, x: &str) -> String {
    let w = g.tensor(&format!("{scope}.weight"), &ln.weight.value());
    let b = g.tensor(&format!("{scope}.bias"), &ln.bias.value());
    g.op(
        scope,
        "LayerNormalization",
        &[x, &w, &b],
        &[
            ("axis", Attr::Int(-1)),
            ("epsilon", Attr::Float(ln.eps as f32)),
        ],
    )
}

/// Self-attention without a mask: x [B, T, D] -> [B, T, D].
pub fn self_attention(g: &mut Graph, scope: &str, a: &MultiHeadAttention, x: &str) -> String {
    let (d, h) = (a.dim(), a.heads);
    let dh = d / h;
    // Reshape's 0 keeps that axis of the input, so B and T stay dynamic.
    let split = g.ints(
        &format!("{scope}.split_heads"),
        &[0, 0, h as i64, dh as i64],
    );
    let merge = g.ints(&format!("{scope}.merge_heads"), &[0, 0, d as i64]);
    let names = a.names;
    let mut heads = |name: &str, l: &Linear, perm: &[i64]| {
        let s = format!("{scope}.{name}");
        let y = linear(g, &s, l, x);
        let y = g.op(&s, "Reshape", &[&y, &split], &[]); // [B, T, h, dh]
        g.op(
            &s,
            "Transpose",
            &[&y],
            &[("perm", Attr::Ints(perm.to_vec()))],
        )
    };
    let q = heads(names.q, &a.q, &[0, 2, 1, 3]); // [B, h, T, dh]
    let kt = heads(names.k, &a.k, &[0, 2, 3, 1]); // [B, h, dh, T]
    let v = heads(names.v, &a.v, &[0, 2, 1, 3]); // [B, h, T, dh]
    let scores = g.op(scope, "MatMul", &[&q, &kt], &[]); // [B, h, T, T]
    let scale = g.scalar(&format!("{scope}.scale"), (1.0 / (dh as f64).sqrt()) as f32);
    let scores = g.op(scope, "Mul", &[&scores, &scale], &[]);
    let p = g.op(scope, "Softmax", &[&scores], &[("axis", Attr::Int(-1))]);
    let out = g.op(scope, "MatMul", &[&p, &v], &[]); // [B, h, T, dh]
    let out = g.op(
        scope,
        "Transpose",
        &[&out],
        &[("perm", Attr::Ints(vec![0, 2, 1, 3]))],
    );
    let merged = g.op(scope, "Reshape", &[&out, &merge], &[]); // [B, T, D]
    linear(g, &format!("{scope}.{}", names.o), &a.o, &merged)
}

/// A pre-LN self-attention block (dropout is the identity in eval mode).
pub fn transformer_block(
    g: &mut Graph,
    scope: &str,
    b: &TransformerBlock,
    x: &str,
) -> Result<String> {
    if b.norm_ctx.is_some() {
        return Err(Error::invalid(format!(
            "{scope} is a cross-attention block, which the ONNX export does not write"
        )));
    }
    let h = layer_norm(g, &format!("{scope}.norm1"), &b.norm1, x);
    let a = self_attention(g, &format!("{scope}.attn"), &b.attn, &h);
    let x = g.op(scope, "Add", &[x, &a], &[]);
    let h = layer_norm(g, &format!("{scope}.norm2"), &b.norm2, &x);
    let m = mlp(g, &format!("{scope}.mlp"), &b.mlp, &h)?;
    Ok(g.op(scope, "Add", &[&x, &m], &[]))
}

/// The convolution with the BatchNorm folded in, as (weights [O, I / groups, kh, kw], bias
/// [O]): W'[o] = W[o] s[o] and b'[o] = (b[o] - mean[o]) s[o] + beta[o], with
/// s = gamma / sqrt(var + eps), computed in f64 and rounded once.
pub fn fold_batch_norm(conv: &Conv2d, bn: &BatchNorm2d) -> (Vec<f32>, Vec<f32>) {
    let w = conv.weight.value();
    let o = w.shape()[0];
    let per_o = w.numel() / o;
    let gamma = bn.weight.value().to_vec_f64();
    let beta = bn.bias.value().to_vec_f64();
    let mean = bn.running_mean.value().to_vec_f64();
    let var = bn.running_var.value().to_vec_f64();
    let bias = conv
        .bias
        .as_ref()
        .map(|b| b.value().to_vec_f64())
        .unwrap_or_else(|| vec![0.0; o]);
    let wv = w.to_vec_f64();
    let mut folded_w = vec![0f32; w.numel()];
    let mut folded_b = vec![0f32; o];
    for c in 0..o {
        let s = gamma[c] / (var[c] + bn.eps).sqrt();
        for k in 0..per_o {
            folded_w[c * per_o + k] = (wv[c * per_o + k] * s) as f32;
        }
        folded_b[c] = ((bias[c] - mean[c]) * s + beta[c]) as f32;
    }
    (folded_w, folded_b)
}

/// relu?(bn(conv(x)) + residual?), the BatchNorm folded into the convolution
/// ([`fold_batch_norm`]): the export has no BatchNormalization node.
pub fn conv_bn(
    g: &mut Graph,
    scope: (&str, &str),
    conv: &Conv2d,
    bn: &BatchNorm2d,
    x: &str,
    residual: Option<&str>,
    relu: bool,
) -> String {
    let (conv_scope, bn_scope) = scope;
    let ws = conv.weight.shape().to_vec(); // [O, I / groups, kh, kw]
    let o = ws[0];
    let (folded_w, folded_b) = fold_batch_norm(conv, bn);
    let wn = g.weight(&format!("{conv_scope}.weight+{bn_scope}"), &ws, &folded_w);
    let bn_ = g.weight(&format!("{conv_scope}.bias+{bn_scope}"), &[o], &folded_b);
    let p = &conv.params;
    let (ph, pw) = (p.padding.0 as i64, p.padding.1 as i64);
    let mut y = g.op(
        conv_scope,
        "Conv",
        &[x, &wn, &bn_],
        &[
            ("kernel_shape", Attr::Ints(vec![ws[2] as i64, ws[3] as i64])),
            (
                "strides",
                Attr::Ints(vec![p.stride.0 as i64, p.stride.1 as i64]),
            ),
            ("pads", Attr::Ints(vec![ph, pw, ph, pw])),
            (
                "dilations",
                Attr::Ints(vec![p.dilation.0 as i64, p.dilation.1 as i64]),
            ),
            ("group", Attr::Int(p.groups as i64)),
        ],
    );
    if let Some(r) = residual {
        y = g.op(conv_scope, "Add", &[&y, r], &[]);
    }
    if relu {
        y = g.op(conv_scope, "Relu", &[&y], &[]);
    }
    y
}

pub fn basic_block(g: &mut Graph, scope: &str, b: &BasicBlock, x: &str) -> String {
    let s = |n: &str| format!("{scope}.{n}");
    let h = conv_bn(g, (&s("conv1"), &s("bn1")), &b.conv1, &b.bn1, x, None, true);
    let skip = match &b.downsample {
        Some((c, bn)) => conv_bn(
            g,
            (&s("downsample.0"), &s("downsample.1")),
            c,
            bn,
            x,
            None,
            false,
        ),
        None => x.to_string(),
    };
    conv_bn(
        g,
        (&s("conv2"), &s("bn2")),
        &b.conv2,
        &b.bn2,
        &h,
        Some(&skip),
        true,
    )
}

/// x [B, C, H, W] -> [B, out] (or [B, C] without a final Linear).
pub fn resnet(g: &mut Graph, scope: &str, r: &ResNet, x: &str) -> String {
    let s = |n: &str| format!("{scope}.{n}");
    let mut h = conv_bn(g, (&s("conv1"), &s("bn1")), &r.conv1, &r.bn1, x, None, true);
    for (i, stage) in r.layers.iter().enumerate() {
        for (j, b) in stage.iter().enumerate() {
            h = basic_block(g, &s(&format!("layer{}.{j}", i + 1)), b, &h);
        }
    }
    let pooled = g.op(scope, "GlobalAveragePool", &[&h], &[]); // [B, C, 1, 1]
    let flat = g.op(scope, "Flatten", &[&pooled], &[("axis", Attr::Int(1))]); // [B, C]
    match &r.fc {
        Some(fc) => linear(g, &s("fc"), fc, &flat),
        None => flat,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use humain_autograd::{no_grad, Var};
    use humain_nn::{Init, ModuleExt};
    use humain_tensor::{Conv2dParams, DType, Rng, Tensor};

    #[test]
    fn folded_batch_norm_is_the_convolution_then_the_norm() {
        let mut init = Init::f32(5);
        let conv = Conv2d::new(
            3,
            4,
            3,
            Conv2dParams::stride(2).with_padding(1),
            false,
            &mut init,
        );
        let bn = BatchNorm2d::new(4, &mut init);
        // Statistics and affine terms away from the identity, so a wrong fold shows.
        let mut rng = Rng::new(9);
        let mut set = |v: &Var, mean: f64, std: f64| {
            v.set_value(rng.normal_tensor(&[4], mean, std, DType::F32))
                .unwrap()
        };
        set(&bn.running_mean, 0.3, 0.5);
        set(&bn.running_var, 1.5, 0.4);
        set(&bn.weight, 1.0, 0.5);
        set(&bn.bias, 0.0, 0.5);
        bn.eval();
        let x = Rng::new(10).normal_tensor(&[2, 3, 9, 9], 0.0, 1.0, DType::F32);
        let want = no_grad(|| bn.forward(&conv.forward(&Var::constant(x.clone())).unwrap()))
            .unwrap()
            .value();
        let (w, b) = fold_batch_norm(&conv, &bn);
        let w = Tensor::from_vec(w, conv.weight.shape()).unwrap();
        let b = Tensor::from_vec(b, &[4]).unwrap();
        let got = x
            .conv2d(&w, &conv.params)
            .unwrap()
            .add(&b.reshape(&[1, 4, 1, 1]).unwrap())
            .unwrap();
        let worst = want
            .to_vec_f64()
            .iter()
            .zip(got.to_vec_f64())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-5, "folded and unfolded differ by {worst}");
    }
}
