//! Every `HUMAIN_*` environment switch of the engine, in one table, read once per process.
//!
//! | variable | values | default | what it does |
//! | --- | --- | --- | --- |
//! | `HUMAIN_ISA` | `scalar`, `avx2`, `avx512` (x86-64); `scalar`, `neon` (aarch64) | the best the CPU has | forces a kernel path, capped at what the CPU has (`dispatch.rs`); how CI tests every path on one machine. The other architecture's paths are an error |
//! | `HUMAIN_MATMUL_PRECISION` | `f32`, `bf16` | `f32` | what f32 products may round their inputs to (`precision.rs`); the CLI's `--matmul-precision` sets the same |
//! | `HUMAIN_KEEP_AWAKE` | `0`, `1` | `1` | whether a training step or a planner keeps the pool's other threads awake between its ops (`awake.rs`) |
//!
//! With the `experiments` cargo feature, three A/B knobs of the hot paths are read too
//! (without it they do not exist, and setting them is an error):
//!
//! | variable | values | default | what it does |
//! | --- | --- | --- | --- |
//! | `HUMAIN_GEMM_FUSE_A` | `0`, `1` | `1` | the kernel packs a strided A itself (`gemm/driver.rs`) |
//! | `HUMAIN_GEMM_B` | `packed`, `inplace`, `auto` | `auto` | B packed into panels, read in place, or by the heuristic |
//! | `HUMAIN_CONV_IMPLICIT` | `0`, `1` | `1` | convolutions on the implicit-GEMM path where it applies |
//!
//! A value that is not one of those listed is an error: [`check`] returns it for the
//! application to report (the CLI refuses to start); a kernel, which cannot fail, uses the
//! default instead.

use crate::precision::MatmulPrecision;
use std::sync::OnceLock;

/// A forced kernel path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IsaRequest {
    Scalar,
    Avx2,
    Avx512,
    Neon,
}

/// How the GEMM treats B (the `experiments` knob `HUMAIN_GEMM_B`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BMode {
    Auto,
    Packed,
    InPlace,
}

/// The switches as read from the environment.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvConfig {
    pub isa: Option<IsaRequest>,
    pub matmul_precision: Option<MatmulPrecision>,
    pub keep_awake: bool,
    pub gemm_fuse_a: bool,
    pub gemm_b: BMode,
    pub conv_implicit: bool,
    /// One line per variable whose value is not allowed.
    pub errors: Vec<String>,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            isa: None,
            matmul_precision: None,
            keep_awake: true,
            gemm_fuse_a: true,
            gemm_b: BMode::Auto,
            conv_implicit: true,
            errors: Vec::new(),
        }
    }
}

fn flag(name: &str, v: &str, errors: &mut Vec<String>) -> Option<bool> {
    match v {
        "0" => Some(false),
        "1" => Some(true),
        _ => {
            errors.push(format!("{name} must be 0 or 1, got '{v}'"));
            None
        }
    }
}

impl EnvConfig {
    /// Reads the switches through `get` (the process environment in [`env`]; a map in the
    /// tests).
    pub fn read(get: impl Fn(&str) -> Option<String>) -> EnvConfig {
        let mut c = EnvConfig::default();
        let mut errors = Vec::new();
        if let Some(v) = get("HUMAIN_ISA") {
            // Only this architecture's paths: a forced path of the other one would quietly
            // run scalar code, and a test meant for it would pass without running it.
            let paths: &[(&str, IsaRequest)] = if cfg!(target_arch = "aarch64") {
                &[("scalar", IsaRequest::Scalar), ("neon", IsaRequest::Neon)]
            } else {
                &[
                    ("scalar", IsaRequest::Scalar),
                    ("avx2", IsaRequest::Avx2),
                    ("avx512", IsaRequest::Avx512),
                ]
            };
            c.isa = paths.iter().find(|(n, _)| *n == v).map(|&(_, r)| r);
            if c.isa.is_none() {
                let names: Vec<&str> = paths.iter().map(|(n, _)| *n).collect();
                errors.push(format!(
                    "HUMAIN_ISA must be one of {} on {}, got '{v}'",
                    names.join(", "),
                    std::env::consts::ARCH
                ));
            }
        }
        if let Some(v) = get("HUMAIN_MATMUL_PRECISION") {
            match MatmulPrecision::parse(&v) {
                Ok(p) => c.matmul_precision = Some(p),
                Err(e) => errors.push(format!("HUMAIN_MATMUL_PRECISION: {e}")),
            }
        }
        if let Some(v) = get("HUMAIN_KEEP_AWAKE") {
            c.keep_awake = flag("HUMAIN_KEEP_AWAKE", &v, &mut errors).unwrap_or(true);
        }
        for knob in [
            "HUMAIN_GEMM_FUSE_A",
            "HUMAIN_GEMM_B",
            "HUMAIN_CONV_IMPLICIT",
        ] {
            let Some(v) = get(knob) else { continue };
            if !cfg!(feature = "experiments") {
                errors.push(format!(
                    "{knob} is an experiment knob, read only in a build with the `experiments` \
                     feature of humain-kernels"
                ));
                continue;
            }
            match knob {
                "HUMAIN_GEMM_FUSE_A" => c.gemm_fuse_a = flag(knob, &v, &mut errors).unwrap_or(true),
                "HUMAIN_CONV_IMPLICIT" => {
                    c.conv_implicit = flag(knob, &v, &mut errors).unwrap_or(true)
                }
                _ => {
                    c.gemm_b = match v.as_str() {
                        "auto" => BMode::Auto,
                        "packed" => BMode::Packed,
                        "inplace" => BMode::InPlace,
                        _ => {
                            errors.push(format!(
                                "HUMAIN_GEMM_B must be auto, packed or inplace, got '{v}'"
                            ));
                            BMode::Auto
                        }
                    }
                }
            }
        }
        c.errors = errors;
        c
    }
}

/// The process's switches, read from the environment on first use.
pub fn env() -> &'static EnvConfig {
    static ENV: OnceLock<EnvConfig> = OnceLock::new();
    ENV.get_or_init(|| EnvConfig::read(|k| std::env::var(k).ok()))
}

/// Err with one line per malformed switch, for the application to report before it starts.
pub fn check() -> Result<(), String> {
    let e = &env().errors;
    if e.is_empty() {
        Ok(())
    } else {
        Err(e.join("; "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn read(pairs: &[(&str, &str)]) -> EnvConfig {
        let m: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        EnvConfig::read(|k| m.get(k).cloned())
    }

    #[test]
    fn an_empty_environment_gives_the_defaults() {
        assert_eq!(read(&[]), EnvConfig::default());
    }

    #[test]
    fn every_listed_value_is_read() {
        // A vector path of this architecture.
        let (name, want) = if cfg!(target_arch = "aarch64") {
            ("neon", IsaRequest::Neon)
        } else {
            ("avx2", IsaRequest::Avx2)
        };
        let c = read(&[
            ("HUMAIN_ISA", name),
            ("HUMAIN_MATMUL_PRECISION", "bf16"),
            ("HUMAIN_KEEP_AWAKE", "0"),
        ]);
        assert_eq!(c.isa, Some(want));
        assert_eq!(c.matmul_precision, Some(MatmulPrecision::Bf16));
        assert!(!c.keep_awake);
        assert!(c.errors.is_empty(), "{:?}", c.errors);
    }

    #[test]
    fn a_value_not_listed_is_an_error_naming_the_variable() {
        let c = read(&[
            ("HUMAIN_ISA", "sse2"),
            ("HUMAIN_MATMUL_PRECISION", "bogus"),
            ("HUMAIN_KEEP_AWAKE", "yes"),
        ]);
        assert_eq!(c.errors.len(), 3, "{:?}", c.errors);
        assert!(c.errors[0].contains("HUMAIN_ISA") && c.errors[0].contains("sse2"));
        assert!(c.errors[1].contains("HUMAIN_MATMUL_PRECISION"));
        assert!(c.errors[2].contains("HUMAIN_KEEP_AWAKE"));
        // The kernels fall back to the defaults.
        assert_eq!((c.isa, c.keep_awake), (None, true));
    }

    #[test]
    fn the_other_architectures_paths_are_refused() {
        let other = if cfg!(target_arch = "aarch64") {
            "avx512"
        } else {
            "neon"
        };
        let c = read(&[("HUMAIN_ISA", other)]);
        assert_eq!(c.isa, None);
        assert_eq!(c.errors.len(), 1, "{:?}", c.errors);
        assert!(
            c.errors[0].contains(other) && c.errors[0].contains(std::env::consts::ARCH),
            "{}",
            c.errors[0]
        );
    }

    #[test]
    fn experiment_knobs_need_the_feature() {
        let c = read(&[("HUMAIN_GEMM_B", "packed"), ("HUMAIN_CONV_IMPLICIT", "0")]);
        if cfg!(feature = "experiments") {
            assert_eq!((c.gemm_b, c.conv_implicit), (BMode::Packed, false));
            assert!(c.errors.is_empty());
        } else {
            assert_eq!((c.gemm_b, c.conv_implicit), (BMode::Auto, true));
            assert_eq!(c.errors.len(), 2);
            assert!(c.errors[0].contains("experiments"));
        }
    }
}
