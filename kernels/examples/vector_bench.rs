//! ns per element of each vector kernel on every path this CPU has, and of im2col against
//! its reference loops. Prints one JSON object.
//!
//! Run: cargo run --release -p humain-kernels --example vector_bench
//! (Single-threaded; numbers are best-of-5 over a 64 Ki-element working set that fits L2.)

use humain_kernels::dispatch::{detected, Isa};
use humain_kernels::im2col::{im2col, im2col_reference, ConvGeom};
use humain_kernels::vector::*;
use std::hint::black_box;
use std::time::Instant;

const N: usize = 1 << 16;

/// Best-of-5 ns per element of `f`, each trial repeated to ~20 ms.
fn time(elems: usize, mut f: impl FnMut()) -> f64 {
    f();
    let t = Instant::now();
    f();
    let once = t.elapsed().as_secs_f64().max(1e-7);
    let reps = ((0.02 / once) as usize).clamp(1, 10_000);
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..reps {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() / reps as f64);
    }
    best * 1e9 / elems as f64
}

fn main() {
    let isas: Vec<Isa> = Isa::ALL.into_iter().filter(|i| i.available()).collect();
    let x: Vec<f32> = (0..N).map(|i| ((i as f32) * 0.618).sin() * 4.0).collect();
    let dy: Vec<f32> = (0..N).map(|i| ((i as f32) * 0.3).cos()).collect();
    let mut y = vec![0.0f32; N];
    let mut dx = vec![0.0f32; N];
    let cols = 1024;
    let rows = N / cols;
    let (mut mean, mut rstd) = (vec![0.0f32; rows], vec![0.0f32; rows]);

    let mut out = Vec::new();
    type Run<'a> = Box<dyn FnMut(Isa) + 'a>;
    let mut kernels: Vec<(&str, Run)> = Vec::new();
    {
        let (x, dy) = (&x, &dy);
        let y = &mut y as *mut Vec<f32>;
        let dx = &mut dx as *mut Vec<f32>;
        let (mean, rstd) = (&mut mean as *mut Vec<f32>, &mut rstd as *mut Vec<f32>);
        // SAFETY: (bench only) the closures run one at a time, never concurrently.
        unsafe {
            kernels.push(("exp", Box::new(move |i| exp_f32_with(i, x, &mut *y))));
            kernels.push(("tanh", Box::new(move |i| tanh_f32_with(i, x, &mut *y))));
            kernels.push(("erf", Box::new(move |i| erf_f32_with(i, x, &mut *y))));
            kernels.push((
                "gelu_tanh",
                Box::new(move |i| gelu_tanh_f32_with(i, x, &mut *y)),
            ));
            kernels.push((
                "gelu_tanh_backward",
                Box::new(move |i| gelu_tanh_backward_f32_with(i, x, dy, &mut *dx)),
            ));
            kernels.push((
                "gelu_erf",
                Box::new(move |i| gelu_erf_f32_with(i, x, &mut *y)),
            ));
            kernels.push((
                "gelu_erf_backward",
                Box::new(move |i| gelu_erf_backward_f32_with(i, x, dy, &mut *dx)),
            ));
            kernels.push((
                "softmax_rows_1024",
                Box::new(move |i| softmax_rows_f32_with(i, x, cols, &mut *y)),
            ));
            kernels.push((
                "softmax_rows_backward_1024",
                Box::new(move |i| softmax_rows_backward_f32_with(i, x, dy, cols, &mut *dx)),
            ));
            kernels.push((
                "layernorm_rows_1024",
                Box::new(move |i| {
                    layernorm_rows_f32_with(i, x, cols, 1e-5, &mut *y, &mut *mean, &mut *rstd)
                }),
            ));
            kernels.push((
                "layernorm_rows_backward_1024",
                Box::new(move |i| {
                    layernorm_rows_backward_f32_with(i, x, &*mean, &*rstd, dy, cols, &mut *dx)
                }),
            ));
            kernels.push(("sum", Box::new(move |i| _ = black_box(sum_f32_with(i, x)))));
            kernels.push(("max", Box::new(move |i| _ = black_box(max_f32_with(i, x)))));
            kernels.push((
                "dot",
                Box::new(move |i| _ = black_box(dot_f32_with(i, x, dy))),
            ));
        }
    }
    // VECTOR_BENCH_ONLY=substring restricts the run to matching entries.
    let only = std::env::var("VECTOR_BENCH_ONLY").unwrap_or_default();
    for (name, run) in kernels.iter_mut().filter(|k| k.0.contains(&only)) {
        let mut fields = Vec::new();
        let mut scalar = 0.0;
        for &isa in &isas {
            let ns = time(N, || run(black_box(isa)));
            if isa == Isa::Scalar {
                scalar = ns;
            }
            fields.push(format!("\"{}\": {:.3}", isa.name(), ns));
        }
        let best = time(N, || run(detected()));
        fields.push(format!("\"speedup\": {:.1}", scalar / best));
        out.push(format!("  \"{name}\": {{{}}}", fields.join(", ")));
    }

    // im2col, 64 channels of 56x56, 3x3 kernels: the fast path against the reference loops.
    for (s, name) in [(1, "im2col_3x3_s1_p1"), (2, "im2col_3x3_s2_p1")] {
        if !name.contains(&only) {
            continue;
        }
        let g = ConvGeom {
            c: 64,
            h: 56,
            w: 56,
            kh: 3,
            kw: 3,
            stride: (s, s),
            pad: (1, 1),
            dilation: (1, 1),
        };
        let (oh, ow) = g.out_hw().unwrap();
        let input: Vec<f32> = (0..g.c * g.h * g.w).map(|i| i as f32).collect();
        let mut colsbuf = vec![0.0f32; g.c * 9 * oh * ow];
        let n = colsbuf.len();
        let fast = time(n, || im2col(&g, black_box(&input), &mut colsbuf));
        let slow = time(n, || im2col_reference(&g, black_box(&input), &mut colsbuf));
        out.push(format!(
            "  \"{name}\": {{\"reference\": {slow:.3}, \"fast\": {fast:.3}, \"speedup\": {:.1}}}",
            slow / fast
        ));
    }
    println!(
        "{{\n  \"unit\": \"ns per element (output element for im2col)\",\n  \"n\": {N},\n{}\n}}",
        out.join(",\n")
    );
}
