//! The one CPU-feature probe: every SIMD path of the CPU code (RANSAC prior, alignment, image
//! resampling) asks [`features`] instead of probing by itself, and benchmarks name the machine
//! with [`description`].

use std::sync::OnceLock;

/// The x86 vector extensions the CPU code dispatches on (all `false` on other architectures).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CpuFeatures {
    /// SSE4.1.
    pub sse41: bool,
    /// AVX2 (256-bit integer and float).
    pub avx2: bool,
    /// Fused multiply-add (FMA3).
    pub fma: bool,
    /// Half-precision conversions (F16C).
    pub f16c: bool,
    /// AVX-512 Foundation.
    pub avx512f: bool,
    /// AVX-512 vector-length extensions.
    pub avx512vl: bool,
    /// AVX-512 byte and word instructions.
    pub avx512bw: bool,
    /// AVX-512 doubleword and quadword instructions.
    pub avx512dq: bool,
}

impl CpuFeatures {
    /// AVX-512 F, VL, BW and DQ together with AVX2 and FMA: what the 512-bit kernels need.
    pub fn avx512_full(&self) -> bool {
        self.avx512f && self.avx512vl && self.avx512bw && self.avx512dq && self.avx2 && self.fma
    }

    fn detect() -> CpuFeatures {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            CpuFeatures {
                sse41: has!("sse4.1"),
                avx2: has!("avx2"),
                fma: has!("fma"),
                f16c: has!("f16c"),
                avx512f: has!("avx512f"),
                avx512vl: has!("avx512vl"),
                avx512bw: has!("avx512bw"),
                avx512dq: has!("avx512dq"),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            CpuFeatures::default()
        }
    }
}

/// The features of this CPU, probed once per process.
pub fn features() -> CpuFeatures {
    static FEATURES: OnceLock<CpuFeatures> = OnceLock::new();
    *FEATURES.get_or_init(CpuFeatures::detect)
}

/// The CPU model, its vector extensions and core count, e.g.
/// `AMD EPYC 7B13 (sse4.1, avx2, fma; 2 cores)`: the line every benchmark report starts with.
pub fn description() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let f = features();
    let ext: Vec<&str> = [
        ("sse4.1", f.sse41),
        ("avx2", f.avx2),
        ("fma", f.fma),
        ("avx512f", f.avx512f),
    ]
    .into_iter()
    .filter_map(|(name, on)| on.then_some(name))
    .collect();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let ext = if ext.is_empty() {
        "no x86 vector extensions".to_string()
    } else {
        ext.join(", ")
    };
    format!("{model} ({ext}; {cores} cores)")
}
