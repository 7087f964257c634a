//! Cache sizes of the machine -> the GEMM block sizes mc, kc, nc.
//!
//! Shape letters: C is M x N, A is M x K, B is K x N. The BLIS loops keep one packed
//! kc x NR micro-panel of B in L1 while the mc x kc block of packed A streams from L2 and
//! the kc x nc block of packed B sits in L3. So kc follows from L1, mc from L2, nc from L3.

use std::sync::OnceLock;

/// Data cache sizes in bytes, per core (L3: the whole cache).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CacheSizes {
    pub l1d: usize,
    pub l2: usize,
    pub l3: usize,
}

impl CacheSizes {
    /// Used when the machine will not tell us: a common desktop/server core of the last
    /// decade (32 KiB L1d, 1 MiB L2, 8 MiB L3).
    pub const DEFAULT: CacheSizes = CacheSizes {
        l1d: 32 << 10,
        l2: 1 << 20,
        l3: 8 << 20,
    };
}

/// Parses sysfs sizes such as "48K", "2048K", "480M".
fn parse_size(s: &str) -> Option<usize> {
    let s = s.trim();
    let (num, mul) = match s.as_bytes().last()? {
        b'K' | b'k' => (&s[..s.len() - 1], 1 << 10),
        b'M' | b'm' => (&s[..s.len() - 1], 1 << 20),
        b'G' | b'g' => (&s[..s.len() - 1], 1 << 30),
        _ => (s, 1),
    };
    num.trim().parse::<usize>().ok().map(|v| v * mul)
}

/// Reads /sys/devices/system/cpu/cpu0/cache/index*/{level,type,size} (Linux). Any level it
/// cannot read keeps its default, so a sandbox without sysfs still gets sane blocks.
fn read_sysfs() -> CacheSizes {
    let mut cs = CacheSizes::DEFAULT;
    for idx in 0..8 {
        let dir = format!("/sys/devices/system/cpu/cpu0/cache/index{idx}");
        let read = |f: &str| std::fs::read_to_string(format!("{dir}/{f}")).ok();
        let (Some(level), Some(ty), Some(size)) = (read("level"), read("type"), read("size"))
        else {
            continue;
        };
        let Some(size) = parse_size(&size) else {
            continue;
        };
        match (level.trim(), ty.trim()) {
            ("1", "Data") | ("1", "Unified") => cs.l1d = size,
            ("2", _) if ty.trim() != "Instruction" => cs.l2 = size,
            ("3", _) if ty.trim() != "Instruction" => cs.l3 = size,
            _ => {}
        }
    }
    cs
}

/// The machine's cache sizes, read once.
pub fn cache_sizes() -> CacheSizes {
    static CS: OnceLock<CacheSizes> = OnceLock::new();
    *CS.get_or_init(read_sysfs)
}

/// Block sizes for one microkernel shape (MR x NR register tile), in elements of f32.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Blocking {
    pub mc: usize,
    pub kc: usize,
    pub nc: usize,
}

fn round_down(x: usize, to: usize) -> usize {
    (x / to * to).max(to)
}

impl Blocking {
    /// Derives mc, kc, nc for an MR x NR microkernel from the cache sizes.
    pub fn new(cs: CacheSizes, mr: usize, nr: usize) -> Blocking {
        let f = std::mem::size_of::<f32>();
        // kc: the B micro-panel (kc x NR) should take about half of L1, leaving the rest for
        // the A micro-panel being streamed through and the C tile. Long kc amortises the
        // load/store of the C tile over more FMAs.
        let kc = (cs.l1d / 2 / (nr * f)).clamp(64, 512);
        let kc = round_down(kc, 8);
        // mc: the packed mc x kc block of A should take about half of L2 (the other half
        // holds the B panel slices and C lines passing through).
        let mc = round_down((cs.l2 / 2 / (kc * f)).clamp(mr, 4096), mr);
        // nc: the packed kc x nc block of B: a quarter of L3, capped so that the buffer stays
        // modest on machines reporting huge (shared, virtualised) L3 sizes.
        let nc = round_down((cs.l3 / 4 / (kc * f)).clamp(nr, 4096), nr);
        Blocking { mc, kc, nc }
    }

    /// Shrinks kc so that K splits into equal blocks (K = 600 with kc 512 becomes two blocks
    /// of 300, not 512 + 88: the short block would pay the full C-tile traffic for few FMAs).
    pub fn kc_for(&self, k: usize) -> usize {
        let blocks = k.div_ceil(self.kc).max(1);
        // kc is a multiple of 8, so rounding a share <= kc up to 4 stays <= kc.
        k.div_ceil(blocks).next_multiple_of(4)
    }

    /// Same for mc over M, kept a multiple of MR.
    pub fn mc_for(&self, m: usize, mr: usize) -> usize {
        let blocks = m.div_ceil(self.mc).max(1);
        m.div_ceil(blocks).next_multiple_of(mr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_sysfs_sizes() {
        assert_eq!(parse_size("48K\n"), Some(48 << 10));
        assert_eq!(parse_size("480M"), Some(480 << 20));
        assert_eq!(parse_size("1024"), Some(1024));
        assert_eq!(parse_size("x"), None);
    }

    #[test]
    fn blocks_are_sane() {
        for cs in [CacheSizes::DEFAULT, cache_sizes()] {
            let b = Blocking::new(cs, 32, 12);
            assert!(b.kc >= 64 && b.kc <= 512 && b.kc.is_multiple_of(8));
            assert!(b.mc >= 32 && b.mc.is_multiple_of(32));
            assert!(b.nc >= 12 && b.nc.is_multiple_of(12));
            for k in [1, 7, 64, 300, 513, 600, 4000] {
                let kc = b.kc_for(k);
                assert!(kc >= 1 && kc <= b.kc.max(4));
            }
        }
    }
}
