//! # omnidrive-mcu
//!
//! The project's `no_std`, allocation-free crates on a bare-metal Cortex-M7: what the
//! robot's computer would run if it were a microcontroller (an STM32H7 class part) rather
//! than a Linux board. Two programs, each the same source on both sides:
//!
//! * `student` — loads the bundled student from flash (`include_model!`), runs it on
//!   raw RGB8 camera frames and prints the logits and the action;
//! * `supervisor` — one arm → Running → e-stop sequence of the safety supervisor against
//!   the three virtual ODrives (factory defaults: the arming configures their watchdogs),
//!   printing every CAN frame on the bus.
//!
//! Built for `thumbv7em-none-eabihf` they run under `qemu-system-arm -M mps2-an500` with
//! semihosting (console, the host's files, the exit status); built for the host they print
//! the reference the emulated run is compared with (`scripts/test.d/17-cortex-m.sh`).
//! [`platform`] is the only part that differs.
#![cfg_attr(target_os = "none", no_std)]

pub mod platform;
pub mod student;
pub mod supervisor;

/// `println!` on the host, semihosting on the microcontroller.
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::platform::print(format_args!("{}\n", format_args!($($arg)*)))
    };
}
