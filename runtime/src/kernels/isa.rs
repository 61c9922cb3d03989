//! Which instruction set the kernels use, chosen once per call.

/// Kernel instruction set. All produce results within rounding of each other; each is
/// deterministic on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// Plain Rust, auto-vectorised for the compile target (SSE2 on x86_64); no FMA.
    Portable,
    /// x86_64 AVX2 + FMA, 8 lanes.
    Avx2Fma,
    /// x86_64 AVX-512F, 16 lanes.
    Avx512,
    /// aarch64 Advanced SIMD (NEON), 4 lanes with fused multiply-add: every aarch64 CPU
    /// (Raspberry Pi 4/5's Cortex-A72/A76, Jetson's Carmel/A78AE) has it.
    Neon,
}

impl Isa {
    /// Every ISA, fastest first (tests, benchmarks and fuzzers iterate over the
    /// [`available`](Isa::available) ones).
    pub const ALL: [Isa; 4] = [Isa::Avx512, Isa::Avx2Fma, Isa::Neon, Isa::Portable];

    /// The best ISA this CPU supports: detected at run time with `std`, otherwise whatever
    /// the compile target enables (`-C target-feature`), else [`Isa::Portable`].
    pub fn detect() -> Isa {
        Isa::ALL.into_iter().find(|i| i.available()).unwrap_or(Isa::Portable)
    }

    /// Whether this CPU can run kernels for `self`.
    pub fn available(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(all(target_arch = "x86_64", feature = "std"))]
            Isa::Avx2Fma => {
                std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
            }
            #[cfg(all(target_arch = "x86_64", feature = "std"))]
            Isa::Avx512 => std::is_x86_feature_detected!("avx512f"),
            #[cfg(all(target_arch = "x86_64", not(feature = "std")))]
            Isa::Avx2Fma => cfg!(all(target_feature = "avx2", target_feature = "fma")),
            #[cfg(all(target_arch = "x86_64", not(feature = "std")))]
            Isa::Avx512 => cfg!(target_feature = "avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx2Fma | Isa::Avx512 => false,
            // NEON is part of the aarch64 baseline (the target enables it by default).
            #[cfg(target_arch = "aarch64")]
            Isa::Neon => cfg!(target_feature = "neon"),
            #[cfg(not(target_arch = "aarch64"))]
            Isa::Neon => false,
        }
    }
}
