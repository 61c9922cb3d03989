//! The simulator's only source of randomness: a seeded PCG stream, so that the same
//! seed reproduces an episode bit for bit (positions, noise and rendered frames).
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

/// Seeded generator (128-bit MCG PCG, `rand_pcg::Pcg64Mcg`): fast, small state,
/// identical output on every platform.
#[derive(Debug, Clone)]
pub struct SimRng(rand_pcg::Pcg64Mcg);

impl SimRng {
    /// A stream from an explicit seed.
    pub fn from_seed(seed: u64) -> Self {
        SimRng(rand_pcg::Pcg64Mcg::seed_from_u64(seed))
    }
    /// Derives an independent child stream (e.g. renderer noise vs world noise), so
    /// that rendering on/off does not change the trajectory.
    pub fn fork(&mut self, salt: u64) -> SimRng {
        let s: u64 = self.0.random::<u64>() ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        SimRng::from_seed(s)
    }
    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.0.random::<f64>()
    }
    /// Standard normal N(0, 1).
    pub fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.0)
    }
    /// Standard normal as f32 (pixel noise).
    pub fn normal_f32(&mut self) -> f32 {
        StandardNormal.sample(&mut self.0)
    }
    /// Uniform integer in `0..n` (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        self.0.random_range(0..n)
    }
    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        self.0.random::<f64>()
    }
}
