//! Our layers as ONNX nodes, each written from the module's own weights and settings (not
//! from a trace), computing what the layer's eval-mode `forward` computes.
//!
//! B batch, T tokens, D width, h heads, dh = D / h, C channels.

use super::graph::Graph;
use super::proto::{self, Attr};
use crate::{Error, Result};
use humain_nn::{
    Activation, BasicBlock, BatchNorm2d, Conv2d, LayerNorm, Linear, Mlp, MultiHeadAttention,
    ResNet, TransformerBlock, Vit,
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

/// A weight [1, K, D] repeated over the batch of `like` (any value whose first axis is
/// the batch B): [B, K, D]. B is read at run time, so the batch stays dynamic.
pub fn expand_to_batch(g: &mut Graph, scope: &str, w: &str, like: &str) -> String {
    let shape = g.op(scope, "Shape", &[like], &[]);
    let (a, b) = (
        g.ints(&format!("{scope}.batch_start"), &[0]),
        g.ints(&format!("{scope}.batch_end"), &[1]),
    );
    let batch = g.op(scope, "Slice", &[&shape, &a, &b], &[]);
    let ones = g.ints(&format!("{scope}.ones"), &[1, 1]);
    let target = g.op(scope, "Concat", &[&batch, &ones], &[("axis", Attr::Int(0))]);
    // Expand broadcasts [1, K, D] against [B, 1, 1]: [B, K, D].
    g.op(scope, "Expand", &[w, &target], &[])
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

/// Key-padding mask of attention: `absent` [Bq, Tk] (nonzero = ignore that key) as the
/// boolean [Bq, 1, 1, Tk] that [`attention`] takes.
pub fn key_padding_mask(g: &mut Graph, scope: &str, absent: &str) -> String {
    let shape = g.ints(&format!("{scope}.mask_shape"), &[0, 1, 1, -1]);
    let m = g.op(scope, "Reshape", &[absent, &shape], &[]);
    g.op(scope, "Cast", &[&m], &[("to", Attr::Int(proto::BOOL))])
}

/// Attention of queries x [B, Tq, D] over a context [B, Tk, Dkv] (x itself when `None`),
/// with an optional key-padding mask from [`key_padding_mask`].
pub fn attention(
    g: &mut Graph,
    scope: &str,
    a: &MultiHeadAttention,
    x: &str,
    ctx: Option<&str>,
    mask: Option<&str>,
) -> String {
    let (d, h) = (a.dim(), a.heads);
    let dh = d / h;
    let c = ctx.unwrap_or(x);
    // Reshape's 0 keeps that axis of the input, so B and T stay dynamic.
    let split = g.ints(
        &format!("{scope}.split_heads"),
        &[0, 0, h as i64, dh as i64],
    );
    let merge = g.ints(&format!("{scope}.merge_heads"), &[0, 0, d as i64]);
    let names = a.names;
    let mut heads = |name: &str, l: &Linear, input: &str, perm: &[i64]| {
        let s = format!("{scope}.{name}");
        let y = linear(g, &s, l, input);
        let y = g.op(&s, "Reshape", &[&y, &split], &[]); // [B, T, h, dh]
        g.op(
            &s,
            "Transpose",
            &[&y],
            &[("perm", Attr::Ints(perm.to_vec()))],
        )
    };
    let q = heads(names.q, &a.q, x, &[0, 2, 1, 3]); // [B, h, Tq, dh]
    let kt = heads(names.k, &a.k, c, &[0, 2, 3, 1]); // [B, h, dh, Tk]
    let v = heads(names.v, &a.v, c, &[0, 2, 1, 3]); // [B, h, Tk, dh]
    let scores = g.op(scope, "MatMul", &[&q, &kt], &[]); // [B, h, Tq, Tk]
    let scale = g.scalar(&format!("{scope}.scale"), (1.0 / (dh as f64).sqrt()) as f32);
    let mut scores = g.op(scope, "Mul", &[&scores, &scale], &[]);
    if let Some(m) = mask {
        let ninf = g.scalar(&format!("{scope}.masked"), f32::NEG_INFINITY);
        scores = g.op(scope, "Where", &[m, &ninf, &scores], &[]);
    }
    let mut p = g.op(scope, "Softmax", &[&scores], &[("axis", Attr::Int(-1))]);
    if mask.is_some() {
        // A query whose every key is masked: our softmax gives a row of zeros (nothing to
        // attend to), ONNX's gives NaN (0 / 0). Zeros, as ours.
        let nan = g.op(scope, "IsNaN", &[&p], &[]);
        let zero = g.scalar(&format!("{scope}.zero"), 0.0);
        p = g.op(scope, "Where", &[&nan, &zero, &p], &[]);
    }
    let out = g.op(scope, "MatMul", &[&p, &v], &[]); // [B, h, Tq, dh]
    let out = g.op(
        scope,
        "Transpose",
        &[&out],
        &[("perm", Attr::Ints(vec![0, 2, 1, 3]))],
    );
    let merged = g.op(scope, "Reshape", &[&out, &merge], &[]); // [B, Tq, D]
    linear(g, &format!("{scope}.{}", names.o), &a.o, &merged)
}

/// A pre-LN block (dropout is the identity in eval mode): self-attention, or with `ctx`
/// cross-attention over it (the block's `norm_ctx` applied to it), then the MLP.
pub fn transformer_block(
    g: &mut Graph,
    scope: &str,
    b: &TransformerBlock,
    x: &str,
    ctx: Option<&str>,
    mask: Option<&str>,
) -> Result<String> {
    let h = layer_norm(g, &format!("{scope}.norm1"), &b.norm1, x);
    let c = match (&b.norm_ctx, ctx) {
        (Some(n), Some(c)) => Some(layer_norm(g, &format!("{scope}.norm_ctx"), n, c)),
        (None, None) => None,
        _ => {
            return Err(Error::invalid(format!(
            "{scope}: a cross-attention block needs a context, a self-attention block takes none"
        )))
        }
    };
    let a = attention(g, &format!("{scope}.attn"), &b.attn, &h, c.as_deref(), mask);
    let x = g.op(scope, "Add", &[x, &a], &[]);
    let h = layer_norm(g, &format!("{scope}.norm2"), &b.norm2, &x);
    let m = mlp(g, &format!("{scope}.mlp"), &b.mlp, &h)?;
    Ok(g.op(scope, "Add", &[&x, &m], &[]))
}

/// A Conv node with `conv`'s stride, padding, dilation and groups; `inputs` are the image,
/// the weights (of shape `ws`) and the bias.
fn conv_node(g: &mut Graph, scope: &str, conv: &Conv2d, ws: &[usize], inputs: &[&str]) -> String {
    let p = &conv.params;
    let (ph, pw) = (p.padding.0 as i64, p.padding.1 as i64);
    g.op(
        scope,
        "Conv",
        inputs,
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
    )
}

/// A convolution on its own (no BatchNorm after it).
pub fn conv(g: &mut Graph, scope: &str, c: &Conv2d, x: &str) -> String {
    let w = g.tensor(&format!("{scope}.weight"), &c.weight.value());
    let ws = c.weight.shape().to_vec();
    match &c.bias {
        Some(b) => {
            let b = g.tensor(&format!("{scope}.bias"), &b.value());
            conv_node(g, scope, c, &ws, &[x, &w, &b])
        }
        None => conv_node(g, scope, c, &ws, &[x, &w]),
    }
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
    let mut y = conv_node(g, conv_scope, conv, &ws, &[x, &wn, &bn_]);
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

/// A DINOv2-layout ViT: images [B, 3, H, W] -> tokens [B, 1 + R + N, D] (CLS, R register
/// tokens, N patches), after the final LayerNorm.
pub fn vit(g: &mut Graph, scope: &str, v: &Vit, x: &str) -> Result<String> {
    let s = |n: &str| format!("{scope}.{n}");
    let e = &v.embeddings;
    let d = e.cls_token.shape()[2] as i64;
    // Patches [B, D, h, w] -> [B, N, D].
    let p = conv(
        g,
        &s("embeddings.patch_embeddings.projection"),
        &e.projection,
        x,
    );
    let flat = g.ints(&s("embeddings.flat"), &[0, d, -1]);
    let p = g.op(&s("embeddings"), "Reshape", &[&p, &flat], &[]);
    let p = g.op(
        &s("embeddings"),
        "Transpose",
        &[&p],
        &[("perm", Attr::Ints(vec![0, 2, 1]))],
    );
    // [CLS, patches] + positions, then the registers after CLS (they have no position).
    let batch_of = |g: &mut Graph, name: &str, t: &humain_tensor::Tensor| {
        let w = g.tensor(&s(&format!("embeddings.{name}")), t);
        expand_to_batch(g, &s(&format!("embeddings.{name}")), &w, x)
    };
    let cls = batch_of(g, "cls_token", &e.cls_token.value());
    let t = g.op(
        &s("embeddings"),
        "Concat",
        &[&cls, &p],
        &[("axis", Attr::Int(1))],
    );
    let pos = g.tensor(
        &s("embeddings.position_embeddings"),
        &e.position_embeddings.value(),
    );
    let mut h = g.op(&s("embeddings"), "Add", &[&t, &pos], &[]);
    if let Some(r) = &e.register_tokens {
        let regs = batch_of(g, "register_tokens", &r.value());
        let (zero, one, end) = (
            g.ints(&s("embeddings.zero"), &[0]),
            g.ints(&s("embeddings.one"), &[1]),
            g.ints(&s("embeddings.end"), &[i64::MAX]),
        );
        let axis = g.ints(&s("embeddings.axis"), &[1]);
        let first = g.op(&s("embeddings"), "Slice", &[&h, &zero, &one, &axis], &[]);
        let rest = g.op(&s("embeddings"), "Slice", &[&h, &one, &end, &axis], &[]);
        h = g.op(
            &s("embeddings"),
            "Concat",
            &[&first, &regs, &rest],
            &[("axis", Attr::Int(1))],
        );
    }
    for (i, l) in v.layers.iter().enumerate() {
        let ls = s(&format!("encoder.layer.{i}"));
        let n = layer_norm(g, &format!("{ls}.norm1"), &l.norm1, &h);
        let a = attention(g, &ls, &l.attention, &n, None, None);
        let l1 = g.tensor(
            &format!("{ls}.layer_scale1.lambda1"),
            &l.layer_scale1.lambda1.value(),
        );
        let a = g.op(&ls, "Mul", &[&a, &l1], &[]);
        h = g.op(&ls, "Add", &[&h, &a], &[]);
        let n = layer_norm(g, &format!("{ls}.norm2"), &l.norm2, &h);
        let m = mlp(g, &format!("{ls}.mlp"), &l.mlp, &n)?;
        let l2 = g.tensor(
            &format!("{ls}.layer_scale2.lambda1"),
            &l.layer_scale2.lambda1.value(),
        );
        let m = g.op(&ls, "Mul", &[&m, &l2], &[]);
        h = g.op(&ls, "Add", &[&h, &m], &[]);
    }
    Ok(layer_norm(g, &s("layernorm"), &v.layernorm, &h))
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
        let bn = BatchNorm2d::new(4, &init);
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
