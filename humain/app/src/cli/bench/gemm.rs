//! `humain bench gemm [--json] [--threads N]`: our f32 GEMM against faer's, measured in the
//! same run, interleaved sample by sample so that machine noise hits both alike.
//!
//! Shape letters: C is M x N, A is M x K, B is K x N (all row-major here).
//! Reproduce: `cargo run --release -p humain -- bench gemm --json`.

use crate::{Error, Result};
use clap::Args;
use humain_kernels::gemm::{gemm_f32, MatMut, MatRef};
use humain_schema::limits::{MAX_BENCH_RUNS, MAX_GEMM_ELEMENTS, MAX_THREADS};
use serde::Serialize;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct GemmArgs {
    /// Print a JSON array instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Only this thread count (default: 1 and 2).
    #[arg(long, value_parser = crate::cli::count_in(1..=MAX_THREADS))]
    pub threads: Option<usize>,
    /// Samples per implementation per configuration (the median is reported; 0 is one).
    #[arg(long, default_value_t = 21, value_parser = crate::cli::count_in(0..=MAX_BENCH_RUNS))]
    pub samples: usize,
    /// Print every sample's GFLOP/s to stderr.
    #[arg(long)]
    pub print_samples: bool,
    /// Only this shape, as MxNxK (default: the list).
    #[arg(long)]
    pub shape: Option<String>,
}

fn parse_shape(s: &str) -> Result<(usize, usize, usize)> {
    let v: Vec<usize> = s
        .split('x')
        .map(|x| {
            x.trim().parse::<usize>().map_err(|_| {
                Error::invalid(format!(
                    "--shape {s}: '{x}' is not a whole number (want MxNxK, e.g. 64x64x64)"
                ))
            })
        })
        .collect::<Result<_>>()?;
    let (m, n, k) = match v[..] {
        [m, n, k] if m > 0 && n > 0 && k > 0 => (m, n, k),
        _ => {
            return Err(Error::invalid(format!(
                "--shape {s}: want MxNxK, e.g. 64x64x64"
            )))
        }
    };
    // A, B and C (and faer's copy of C) are all allocated: their sum is bounded before any
    // is, without overflow.
    let elements = m
        .checked_mul(k)
        .zip(k.checked_mul(n))
        .zip(m.checked_mul(n))
        .and_then(|((a, b), c)| a.checked_add(b)?.checked_add(c));
    if elements.is_none_or(|e| e > MAX_GEMM_ELEMENTS) {
        return Err(Error::invalid(format!(
            "--shape {s}: A, B and C of more than {MAX_GEMM_ELEMENTS} elements together (1 GiB of f32) are beyond this benchmark"
        )));
    }
    Ok((m, n, k))
}

/// The shapes (M, N, K) of the issue: square sizes and the transformer / conv-like ones.
const SHAPES: [(usize, usize, usize); 11] = [
    (64, 64, 64),
    (256, 256, 256),
    (512, 512, 512),
    (1024, 1024, 1024),
    (2048, 2048, 2048),
    (48, 384, 384),
    (96, 1536, 384),
    (96, 384, 1536),
    (600, 128, 128),
    (4096, 64, 576),
    (64, 4096, 576),
];

/// Estimated single-core AVX-512 f32 FMA peak of this (Sapphire Rapids-class) machine:
/// 2 FMA ports x 16 lanes x 2 flops x ~3.3 GHz. An estimate, not a measurement.
const PEAK_GFLOPS_PER_CORE_ESTIMATE: f64 = 211.0;

#[derive(Serialize, Debug)]
struct Row {
    m: usize,
    n: usize,
    k: usize,
    threads: usize,
    ours_gflops: f64,
    faer_gflops: f64,
    ratio: f64,
    /// ours / peak_gflops_estimate.
    peak_fraction: f64,
    /// 211 GFLOP/s x threads: an estimated, not measured, AVX-512 FMA peak.
    peak_gflops_estimate: f64,
    /// Median over samples of ours / faer, each pair measured back to back: on a shared
    /// machine the two of a pair mostly see the same load, so this is steadier than `ratio`.
    paired_ratio_median: f64,
    /// The best sample of each (less sensitive to other processes on a shared machine).
    ours_best_gflops: f64,
    faer_best_gflops: f64,
    /// Largest |ours - faer| over C, and the tolerance it passed.
    max_abs_diff: f64,
    /// Ours: `f32`, or `bf16` (AMX tiles) under `--matmul-precision bf16`; faer is f32.
    matmul_precision: &'static str,
}

fn fill(len: usize, seed: u64) -> Vec<f32> {
    let mut s = seed ^ 0x9e37_79b9_7f4a_7c15;
    (0..len)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn measure(
    m: usize,
    n: usize,
    k: usize,
    threads: usize,
    samples: usize,
    print_samples: bool,
) -> Result<Row> {
    let a = fill(m * k, 1);
    let b = fill(k * n, 2);
    let mut c_ours = vec![0f32; m * n];
    let mut c_faer = vec![0f32; m * n];
    let par = if threads == 1 {
        faer::Par::Seq
    } else {
        faer::Par::rayon(threads)
    };
    let mut ours = || {
        gemm_f32(
            1.0,
            MatRef::row_major(&a, m, k),
            MatRef::row_major(&b, k, n),
            0.0,
            MatMut::row_major(&mut c_ours, m, n),
        )
    };
    let mut theirs = || {
        faer::linalg::matmul::matmul(
            faer::MatMut::from_row_major_slice_mut(&mut c_faer, m, n),
            faer::Accum::Replace,
            faer::MatRef::from_row_major_slice(&a, m, k),
            faer::MatRef::from_row_major_slice(&b, k, n),
            1.0f32,
            par,
        )
    };
    // Warm-up (page faults, packing buffers, thread wake-up) and a time estimate.
    let t0 = Instant::now();
    ours();
    theirs();
    ours();
    theirs();
    let once = t0.elapsed().as_secs_f64() / 4.0;
    // Each sample repeats the call for about 4 ms: long against timer resolution and
    // per-call jitter, short against the scheduler's time slice, so that on a shared
    // machine most samples run uninterrupted and the median reflects the code.
    let reps = ((0.004 / once.max(1e-9)).ceil() as usize).max(1);
    let flops = 2.0 * m as f64 * n as f64 * k as f64 * reps as f64;
    let time = |f: &mut dyn FnMut()| {
        let t = Instant::now();
        for _ in 0..reps {
            f();
        }
        let dt = t.elapsed().max(Duration::from_nanos(1)).as_secs_f64();
        flops / dt / 1e9
    };
    let (mut g_ours, mut g_faer) = (Vec::new(), Vec::new());
    for s in 0..samples {
        // Alternate which goes first, so neither always runs on a warmer machine.
        if s % 2 == 0 {
            g_ours.push(time(&mut ours));
            g_faer.push(time(&mut theirs));
        } else {
            g_faer.push(time(&mut theirs));
            g_ours.push(time(&mut ours));
        }
    }
    // A wrong fast GEMM is worthless: both must agree (values in [-1, 1], K-term sums).
    // (f64::max would skip a NaN, so non-finite output is checked on its own.)
    let max_abs_diff = c_ours
        .iter()
        .zip(&c_faer)
        .map(|(x, y)| (x - y).abs() as f64)
        .fold(0.0, f64::max);
    // With bf16 products each input carries a relative rounding of up to 2^-9, so the
    // K-term sums (terms of size about 1/3) drift by about sqrt(K) * 2^-9 / 3; the bound
    // is five times that, still far below what a misplaced element would cost.
    let bf16 = humain_kernels::precision::bf16_matmul_active();
    let tol = if bf16 {
        8e-3 * (k as f64).sqrt()
    } else {
        4e-6 * k as f64
    };
    // And both against an f64 dot product at a few spread-out entries, so that agreeing
    // with faer cannot hide a shared mistake (e.g. an untouched output buffer).
    let probe_ok = (0..16).all(|t| {
        let (i, j) = ((t * 7919) % m, (t * 104_729 + 3) % n);
        let want: f64 = (0..k)
            .map(|p| a[i * k + p] as f64 * b[p * n + j] as f64)
            .sum();
        (c_ours[i * n + j] as f64 - want).abs() <= tol
    });
    if !probe_ok {
        return Err(Error::invalid(format!(
            "gemm {m}x{n}x{k} on {threads} threads: ours differs from an f64 reference"
        )));
    }
    let finite = c_ours.iter().all(|x| x.is_finite());
    // faer is plain f32: against bf16 products the difference is the rounding itself.
    if !finite || max_abs_diff > tol {
        return Err(Error::invalid(format!(
            "gemm {m}x{n}x{k} on {threads} threads: ours and faer differ by {max_abs_diff} (tol {tol})"
        )));
    }
    if print_samples {
        // On a shared machine samples are multimodal (a full core, half, a third...): this
        // shows which mode the median landed in.
        let r = |v: &[f64]| v.iter().map(|x| x.round() as i64).collect::<Vec<_>>();
        eprintln!(
            "{m}x{n}x{k} t={threads} ours GFLOP/s samples {:?}",
            r(&g_ours)
        );
        eprintln!(
            "{m}x{n}x{k} t={threads} faer GFLOP/s samples {:?}",
            r(&g_faer)
        );
    }
    let best = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let (ob, fb) = (best(&g_ours), best(&g_faer));
    let paired = median(g_ours.iter().zip(&g_faer).map(|(o, f)| o / f).collect());
    let (o, f) = (median(g_ours), median(g_faer));
    Ok(Row {
        m,
        n,
        k,
        threads,
        ours_gflops: o,
        faer_gflops: f,
        ratio: o / f,
        peak_fraction: o / (PEAK_GFLOPS_PER_CORE_ESTIMATE * threads as f64),
        peak_gflops_estimate: PEAK_GFLOPS_PER_CORE_ESTIMATE * threads as f64,
        paired_ratio_median: paired,
        ours_best_gflops: ob,
        faer_best_gflops: fb,
        max_abs_diff,
        matmul_precision: if bf16 { "bf16" } else { "f32" },
    })
}

pub fn run(args: GemmArgs) -> Result<()> {
    let thread_counts = match args.threads {
        Some(t) => vec![t],
        None => vec![1, 2],
    };
    let shapes = match &args.shape {
        Some(s) => vec![parse_shape(s)?],
        None => SHAPES.to_vec(),
    };
    let mut rows = Vec::new();
    for &t in &thread_counts {
        // Our GEMM takes its thread count from the pool it runs in; faer gets the same.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .map_err(|e| Error::invalid(format!("thread pool: {e}")))?;
        for &(m, n, k) in &shapes {
            let row =
                pool.install(|| measure(m, n, k, t, args.samples.max(1), args.print_samples))?;
            if !args.json {
                eprintln!(
                    "{m:>5} x {n:>5} x {k:>5}  t={t}  ours {:>7.1}  faer {:>7.1}  ratio {:.2}  paired {:.2}  (best {:.1} / {:.1})",
                    row.ours_gflops, row.faer_gflops, row.ratio, row.paired_ratio_median, row.ours_best_gflops, row.faer_best_gflops
                );
            }
            rows.push(row);
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        println!(
            "{:>5} {:>5} {:>5} {:>7} {:>12} {:>12} {:>7} {:>7} {:>10}",
            "M", "N", "K", "threads", "ours GF/s", "faer GF/s", "ratio", "paired", "peak~"
        );
        for r in &rows {
            println!(
                "{:>5} {:>5} {:>5} {:>7} {:>12.1} {:>12.1} {:>7.2} {:>7.2} {:>9.0}%",
                r.m,
                r.n,
                r.k,
                r.threads,
                r.ours_gflops,
                r.faer_gflops,
                r.ratio,
                r.paired_ratio_median,
                100.0 * r.peak_fraction
            );
        }
        println!("peak~: ours / (211 GFLOP/s x threads), 211 being an estimated one-core peak");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_and_thread_counts_past_their_limits_are_refused() {
        assert_eq!(parse_shape("64x32x16").unwrap(), (64, 32, 16));
        for bad in [
            "100000x100000x100000",
            "18446744073709551615x2x2",
            "0x4x4",
            "4x4",
            // Each matrix within 2^28 elements, the three together beyond.
            "16384x16384x16384",
        ] {
            assert!(parse_shape(bad).is_err(), "{bad}");
        }
        let e = parse_shape("16384x16384x16384").unwrap_err().to_string();
        assert!(e.contains("1 GiB"), "{e}");
        use clap::Parser;
        for (flag, v) in [
            ("--threads", "0"),
            ("--threads", "100000"),
            ("--samples", "4294967296"),
        ] {
            let e = crate::cli::Cli::try_parse_from(["humain", "bench", "gemm", flag, v])
                .unwrap_err()
                .to_string();
            assert!(e.contains(flag) && e.contains("is not in"), "{e}");
        }
    }
}
