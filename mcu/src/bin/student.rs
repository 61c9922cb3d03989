//! The bundled student on a bare-metal Cortex-M7 (or the host): see `omnidrive_mcu::student`.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(target_os = "none")]
use panic_semihosting as _;

use omnidrive_mcu::{outln, platform, student};
use omnidrive_runtime::include_model;

/// The arena, in RAM (`.bss`): the student needs 34 816 f32 (136 KiB).
const ARENA_LEN: usize = 36_000;
static mut ARENA: [f32; ARENA_LEN] = [0.0; ARENA_LEN];
static mut FRAME: [u8; student::FRAME_CAPACITY] = [0; student::FRAME_CAPACITY];

fn run() -> bool {
    // SAFETY: called once, before anything else touches the buffers.
    let (arena, frame) = unsafe { (&mut *core::ptr::addr_of_mut!(ARENA), &mut *core::ptr::addr_of_mut!(FRAME)) };
    match student::run(include_model!("../../../models/student.odm"), arena, frame) {
        Ok(n) => {
            if let Some(bytes) = platform::stack_used() {
                outln!("stack: {bytes} bytes used");
            }
            outln!("ok: {n} frame(s)");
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
