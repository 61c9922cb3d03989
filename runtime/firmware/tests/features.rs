//! `Features::of_binary` reads what a firmware file was built with (how `omnidrive flash`
//! validates a config for a cross-built firmware it cannot run): on this test's own
//! binary it must give this build's features, with or without `--features v4l2`.
use omnidrive_firmware::config::Features;

#[test]
fn the_firmware_binary_carries_exactly_its_features() {
    let bytes = std::fs::read(env!("CARGO_BIN_EXE_omnidrive-firmware")).unwrap();
    assert_eq!(Features::of_binary(&bytes), Features::THIS_BUILD);
    assert_eq!(Features::of_binary(b"\x7fELF not a firmware"), Features { v4l2: false });
}
