//! Runs built from a firmware [`Config`]: the simulator's timing and the scenario bounds
//! come from the same file the firmware reads, so the two sides cannot disagree; tasks ×
//! seeds × episodes in one call.

use omnidrive_firmware::config::Config;
use omnidrive_firmware::transport::Transport;

use super::episode::{Driver, EpisodeOptions, EpisodeResult, TickChecks, run_episode};
use super::failure::HilResult;
use super::scenario::Bounds;
use super::sim::{FirmwareSide, HilConfig, HilSim};
use crate::env::{Env, EnvConfig};
use crate::eval::episode_seed;
use crate::rng::SimRng;
use crate::task::Task;

/// The simulator timing for a firmware configured by `cfg`.
pub fn hil_config_for(cfg: &Config) -> HilConfig {
    HilConfig {
        period_us: u64::from(cfg.clock.control_period_ms) * 1000,
        heartbeat_period_us: u64::from(cfg.supervisor.heartbeat_period_ms) * 1000,
        ..HilConfig::default()
    }
}

/// The scenario bounds for a firmware configured by `cfg`.
pub fn bounds_for(cfg: &Config) -> Bounds {
    Bounds {
        period_us: u64::from(cfg.clock.control_period_ms) * 1000,
        deadman_us: u64::from(cfg.supervisor.deadman_ms) * 1000,
        heartbeat_period_us: u64::from(cfg.supervisor.heartbeat_period_ms) * 1000,
        odrive_watchdog_us: u64::from(cfg.supervisor.odrive_watchdog_ms) * 1000,
        arming_timeout_us: u64::from(cfg.supervisor.arming_timeout_ms) * 1000,
    }
}

/// A simulator for `cfg` on `bus`.
pub fn sim_for<T: Transport>(cfg: &Config, bus: T) -> HilResult<HilSim<T>> {
    let kin = omnidrive_wheel_control::kinematics::Kinematics::new(&cfg.robot)
        .map_err(|e| super::HilError::Setup(format!("robot geometry: {e}")))?;
    Ok(HilSim::new(bus, kin, hil_config_for(cfg)))
}

/// Runs `episodes` seeded episodes of each task (seed of episode i = `episode_seed(seed, i)`,
/// as `omnidrive eval`); `each` sees every result as it finishes.
#[allow(clippy::too_many_arguments)]
pub fn run_tasks<T: Transport>(
    sim: &mut HilSim<T>,
    fw: &mut dyn FirmwareSide,
    tasks: &[Task],
    episodes: usize,
    seed: u64,
    driver: &mut Driver<'_>,
    opts: &EpisodeOptions,
    checks: &mut TickChecks,
    mut each: impl FnMut(&EpisodeResult),
) -> HilResult<Vec<EpisodeResult>> {
    let mut out = Vec::with_capacity(tasks.len() * episodes);
    for &task in tasks {
        for i in 0..episodes {
            let s = episode_seed(seed, i);
            let mut env = Env::new(EnvConfig::new(task), s)?;
            let mut rng = SimRng::from_seed(s ^ 0x5151);
            let r = run_episode(sim, fw, &mut env, driver, opts, &mut rng, checks)?;
            each(&r);
            out.push(r);
        }
    }
    Ok(out)
}
