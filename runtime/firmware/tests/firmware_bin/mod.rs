//! Starting the firmware binary from a test, also when the test runs under an emulator.
use std::process::Command;

/// A command that starts the firmware binary built for this test. Under
/// `OMNIDRIVE_TEST_RUNNER` (e.g. `qemu-aarch64`, set by
/// scripts/test.d/18-aarch64.sh and 65-firmware-vcan.sh) it starts through that emulator: cargo runs the test
/// binary through its `runner`, but a child process of another architecture needs one too
/// (this host has no binfmt_misc to do it).
pub fn command() -> Command {
    let bin = env!("CARGO_BIN_EXE_omnidrive-firmware");
    match std::env::var("OMNIDRIVE_TEST_RUNNER") {
        Ok(runner) if !runner.trim().is_empty() => {
            let mut words = runner.split_whitespace();
            let mut c = Command::new(words.next().expect("non-empty runner"));
            c.args(words).arg(bin);
            c
        }
        _ => Command::new(bin),
    }
}

