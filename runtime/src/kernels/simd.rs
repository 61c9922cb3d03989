//! A minimal SIMD abstraction so each kernel is written once and instantiated per ISA.
//!
//! The generic kernels are `#[inline(always)]` and are only called from functions carrying
//! `#[target_feature(enable = ...)]`, so the intrinsics below inline into code compiled for
//! that ISA. [`Portable`] uses plain arrays that LLVM auto-vectorises for the baseline
//! target (SSE2 on x86_64) and any other architecture.

/// One vector register's worth of `f32` lanes.
///
/// Every operation is `unsafe`: the x86 implementations execute AVX2/FMA or AVX-512
/// instructions, which fault (SIGILL) on a CPU without them. The only callers are the
/// generic kernels, reached through `kernels::conv2d`'s dispatch on the detected
/// `kernels::isa::Isa`, so that dispatch is where the CPU check lives.
///
/// # Safety (all methods)
/// The CPU must support the implementing type's ISA (`Avx2`: avx2 + fma; `Avx512`:
/// avx512f; `Portable`: any).
pub(crate) trait Simd {
    /// The register type.
    type V: Copy;
    /// Lanes per register.
    const LANES: usize;
    /// All lanes zero.
    ///
    /// # Safety
    /// See the trait: the CPU supports this ISA.
    unsafe fn zero() -> Self::V;
    /// All lanes `x`.
    ///
    /// # Safety
    /// See the trait: the CPU supports this ISA.
    unsafe fn splat(x: f32) -> Self::V;
    /// Unaligned load of `LANES` values.
    ///
    /// # Safety
    /// `p .. p + LANES` must be readable, and the CPU supports this ISA.
    unsafe fn load(p: *const f32) -> Self::V;
    /// Unaligned store of `LANES` values.
    ///
    /// # Safety
    /// `p .. p + LANES` must be writable, and the CPU supports this ISA.
    unsafe fn store(p: *mut f32, v: Self::V);
    /// `a * b + c` (fused where the ISA has FMA).
    ///
    /// # Safety
    /// See the trait: the CPU supports this ISA.
    unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// Lane-wise maximum (`a > b ? a : b`).
    ///
    /// # Safety
    /// See the trait: the CPU supports this ISA.
    unsafe fn max(a: Self::V, b: Self::V) -> Self::V;
}

/// Baseline: 8-lane arrays, multiply then add (no FMA assumption), auto-vectorised.
pub(crate) struct Portable;

impl Simd for Portable {
    type V = [f32; 8];
    const LANES: usize = 8;
    #[inline(always)]
    unsafe fn zero() -> Self::V {
        [0.0; 8]
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> Self::V {
        [x; 8]
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self::V {
        // SAFETY: the caller guarantees 8 readable elements.
        unsafe { core::ptr::read_unaligned(p.cast::<[f32; 8]>()) }
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: Self::V) {
        // SAFETY: the caller guarantees 8 writable elements.
        unsafe { core::ptr::write_unaligned(p.cast::<[f32; 8]>(), v) }
    }
    #[inline(always)]
    unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        let mut r = c;
        for i in 0..8 {
            r[i] += a[i] * b[i];
        }
        r
    }
    #[inline(always)]
    unsafe fn max(a: Self::V, b: Self::V) -> Self::V {
        let mut r = a;
        for i in 0..8 {
            r[i] = if a[i] > b[i] { a[i] } else { b[i] };
        }
        r
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use x86::{Avx2, Avx512};
#[cfg(target_arch = "aarch64")]
pub(crate) use arm::Neon;

#[cfg(target_arch = "aarch64")]
mod arm {
    use super::Simd;
    use core::arch::aarch64::*;

    /// aarch64 NEON, 4 lanes. Only used inside `#[target_feature(enable = "neon")]` code.
    /// `max` is `vmaxq_f32`, which returns NaN when either lane is NaN (the portable and
    /// x86 kernels return the second operand); finite inputs give identical results.
    pub(crate) struct Neon;

    // SAFETY (all intrinsic calls below): reached only from `neon` target-feature code on
    // an aarch64 CPU (NEON is baseline there); pointer validity is the caller's contract
    // as documented on the trait.
    impl Simd for Neon {
        type V = float32x4_t;
        const LANES: usize = 4;
        #[inline(always)]
        unsafe fn zero() -> float32x4_t {
            unsafe { vdupq_n_f32(0.0) }
        }
        #[inline(always)]
        unsafe fn splat(x: f32) -> float32x4_t {
            unsafe { vdupq_n_f32(x) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> float32x4_t {
            unsafe { vld1q_f32(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: float32x4_t) {
            unsafe { vst1q_f32(p, v) }
        }
        #[inline(always)]
        unsafe fn fma(a: float32x4_t, b: float32x4_t, c: float32x4_t) -> float32x4_t {
            unsafe { vfmaq_f32(c, a, b) }
        }
        #[inline(always)]
        unsafe fn max(a: float32x4_t, b: float32x4_t) -> float32x4_t {
            unsafe { vmaxq_f32(a, b) }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Simd;
    use core::arch::x86_64::*;

    /// AVX2 + FMA, 8 lanes. Only used inside `#[target_feature(enable = "avx2,fma")]` code.
    pub(crate) struct Avx2;

    // SAFETY (all intrinsic calls below): these methods are only reached from functions
    // compiled with the matching target features, after run-time detection said the CPU has
    // them; pointer validity is the caller's contract as documented on the trait.
    impl Simd for Avx2 {
        type V = __m256;
        const LANES: usize = 8;
        #[inline(always)]
        unsafe fn zero() -> __m256 {
            unsafe { _mm256_setzero_ps() }
        }
        #[inline(always)]
        unsafe fn splat(x: f32) -> __m256 {
            unsafe { _mm256_set1_ps(x) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> __m256 {
            unsafe { _mm256_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: __m256) {
            unsafe { _mm256_storeu_ps(p, v) }
        }
        #[inline(always)]
        unsafe fn fma(a: __m256, b: __m256, c: __m256) -> __m256 {
            unsafe { _mm256_fmadd_ps(a, b, c) }
        }
        #[inline(always)]
        unsafe fn max(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_max_ps(a, b) }
        }
    }

    /// AVX-512F, 16 lanes. Only used inside `#[target_feature(enable = "avx512f")]` code.
    pub(crate) struct Avx512;

    impl Simd for Avx512 {
        type V = __m512;
        const LANES: usize = 16;
        #[inline(always)]
        unsafe fn zero() -> __m512 {
            unsafe { _mm512_setzero_ps() }
        }
        #[inline(always)]
        unsafe fn splat(x: f32) -> __m512 {
            unsafe { _mm512_set1_ps(x) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> __m512 {
            unsafe { _mm512_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: __m512) {
            unsafe { _mm512_storeu_ps(p, v) }
        }
        #[inline(always)]
        unsafe fn fma(a: __m512, b: __m512, c: __m512) -> __m512 {
            unsafe { _mm512_fmadd_ps(a, b, c) }
        }
        #[inline(always)]
        unsafe fn max(a: __m512, b: __m512) -> __m512 {
            unsafe { _mm512_max_ps(a, b) }
        }
    }
}
