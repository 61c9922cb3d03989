//! SIGTERM / SIGINT: the handler only sets a flag (async-signal-safe, via `signal-hook`);
//! the main loop sees it at the next iteration, sends zero setpoints and
//! `Set_Axis_State(IDLE)` to every wheel ([`omnidrive_runtime::control::ControlLoop::shutdown`])
//! and exits 0.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// Registers SIGTERM and SIGINT to set the returned flag.
pub fn register() -> std::io::Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&flag))?;
    }
    Ok(flag)
}
