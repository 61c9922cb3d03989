//! Arm → Running → e-stop against the virtual ODrives on a bare-metal Cortex-M7 (or the
//! host): see `omnidrive_mcu::supervisor`.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(target_os = "none")]
use panic_semihosting as _;

use omnidrive_mcu::{outln, platform, supervisor};

fn run() -> bool {
    match supervisor::run() {
        Ok(n) => {
            if let Some(bytes) = platform::stack_used() {
                outln!("stack: {bytes} bytes used");
            }
            outln!("ok: {n} frames");
            true
        }
        Err(e) => {
            outln!("error: {e}");
            false
        }
    }
}

#[cfg(target_os = "none")]
#[cortex_m_rt::entry]
fn main() -> ! {
    platform::exit(run())
}

#[cfg(not(target_os = "none"))]
fn main() {
    platform::exit(run())
}
