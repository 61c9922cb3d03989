//! f32 compute kernels over channel-last tensors, with run-time ISA dispatch.

pub(crate) mod conv;
pub(crate) mod dense;
mod isa;
pub(crate) mod pool;
mod simd;

pub use isa::Isa;

use conv::{ConvGeom, conv2d_generic};
use pool::PoolGeom;
use simd::Portable;

/// Register blocking per ISA: `PB` output pixels × `NV` vectors of output channels.
/// AVX-512: 6 px × 64 ch = 24 of 32 zmm accumulators; AVX2: 6 px × 16 ch = 12 of 16 ymm.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::conv::{ConvGeom, conv2d_generic};
    use super::pool::PoolGeom;
    use super::simd::{Avx2, Avx512};

    /// [`conv2d_generic`] with AVX-512F kernels.
    ///
    /// # Safety
    /// The caller must have checked that the CPU supports AVX-512F
    /// ([`Isa::Avx512`](super::Isa::Avx512)`.available()`), and the slices and geometry must
    /// satisfy [`conv2d_generic`]'s contract (as checked by [`conv2d`](super::conv2d)).
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn conv_avx512(
        g: &ConvGeom,
        input: &[f32],
        w: &[f32],
        bias: Option<&[f32]>,
        relu: bool,
        pool: Option<(&PoolGeom, &mut [f32])>,
        out: &mut [f32],
    ) {
        // SAFETY: forwarded contract of `conv2d_generic`; the CPU has AVX-512F (checked by
        // the dispatcher).
        unsafe { conv2d_generic::<Avx512, 6, 4, 4>(g, input, w, bias, relu, pool, out) }
    }

    /// [`conv2d_generic`] with AVX2 + FMA kernels.
    ///
    /// # Safety
    /// The caller must have checked that the CPU supports AVX2 and FMA
    /// ([`Isa::Avx2Fma`](super::Isa::Avx2Fma)`.available()`), and the slices and geometry
    /// must satisfy [`conv2d_generic`]'s contract (as checked by [`conv2d`](super::conv2d)).
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn conv_avx2(
        g: &ConvGeom,
        input: &[f32],
        w: &[f32],
        bias: Option<&[f32]>,
        relu: bool,
        pool: Option<(&PoolGeom, &mut [f32])>,
        out: &mut [f32],
    ) {
        // SAFETY: as above, with AVX2 + FMA.
        unsafe { conv2d_generic::<Avx2, 6, 2, 4>(g, input, w, bias, relu, pool, out) }
    }
}

/// NEON: 6 px × 4 vectors of 4 channels = 24 of the 32 v-registers as accumulators, as
/// the AVX-512 blocking (the weights of one step take 4 more, the broadcast input one).
#[cfg(target_arch = "aarch64")]
mod arm {
    use super::conv::{ConvGeom, conv2d_generic};
    use super::pool::PoolGeom;
    use super::simd::Neon;

    /// [`conv2d_generic`] with NEON kernels.
    ///
    /// # Safety
    /// The caller must have checked that the CPU supports NEON
    /// ([`Isa::Neon`](super::Isa::Neon)`.available()`), and the slices and geometry must
    /// satisfy [`conv2d_generic`]'s contract (as checked by [`conv2d`](super::conv2d)).
    #[target_feature(enable = "neon")]
    pub(super) unsafe fn conv_neon(
        g: &ConvGeom,
        input: &[f32],
        w: &[f32],
        bias: Option<&[f32]>,
        relu: bool,
        pool: Option<(&PoolGeom, &mut [f32])>,
        out: &mut [f32],
    ) {
        // SAFETY: forwarded contract of `conv2d_generic`; aarch64 CPUs have NEON.
        unsafe { conv2d_generic::<Neon, 6, 4, 4>(g, input, w, bias, relu, pool, out) }
    }
}

/// A slice was shorter than its geometry needs (cannot happen for a validated model).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct LengthError;

/// Convolution with fused bias / ReLU / optional max pool (`pool`: geometry + ring buffer).
/// Checks every slice length against the geometry before entering the unsafe kernels.
#[allow(clippy::too_many_arguments)]
pub(crate) fn conv2d(
    isa: Isa,
    g: &ConvGeom,
    input: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    relu: bool,
    pool: Option<(&PoolGeom, &mut [f32])>,
    out: &mut [f32],
) -> Result<(), LengthError> {
    let ok = input.len() >= g.ih * g.iw * g.cin
        && w.len() >= g.kh * g.kw * g.cin * g.cout
        && bias.is_none_or(|b| b.len() >= g.cout)
        && g.pt < g.kh
        && g.pl < g.kw
        && match &pool {
            None => out.len() >= g.oh * g.ow * g.cout,
            Some((p, ring)) => {
                ring.len() >= p.kh * g.ow * g.cout
                    && out.len() >= p.oh * p.ow * p.c
                    && p.ih == g.oh
                    && p.iw == g.ow
                    && p.c == g.cout
                    && p.sh <= p.kh
            }
        };
    // Every window starts inside the padded input and touches at least one real row/column,
    // so the kernels never form a pointer outside `input`.
    let starts_inside = |o: usize, s: usize, pad: usize, i: usize| o == 0 || (o - 1) * s < i + pad;
    let ok = ok
        && g.sh > 0
        && g.sw > 0
        && starts_inside(g.oh, g.sh, g.pt, g.ih)
        && starts_inside(g.ow, g.sw, g.pl, g.iw);
    if !ok {
        return Err(LengthError);
    }
    if !isa.available() {
        return Err(LengthError);
    }
    match isa {
        // SAFETY: lengths checked above; geometry validated at load.
        Isa::Portable => unsafe {
            conv2d_generic::<Portable, 4, 2, 4>(g, input, w, bias, relu, pool, out)
        },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, and `isa.available()` confirmed AVX-512F on this CPU.
        Isa::Avx512 => unsafe { x86::conv_avx512(g, input, w, bias, relu, pool, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, AVX2 + FMA confirmed.
        Isa::Avx2Fma => unsafe { x86::conv_avx2(g, input, w, bias, relu, pool, out) },
        #[cfg(target_arch = "aarch64")]
        // SAFETY: as above, `isa.available()` confirmed NEON.
        Isa::Neon => unsafe { arm::conv_neon(g, input, w, bias, relu, pool, out) },
        // `isa.available()` is false for the others on this architecture (returned above).
        _ => return Err(LengthError),
    }
    Ok(())
}
