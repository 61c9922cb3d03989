//! A/B model slots: a bad blob never replaces a good one.

mod common;

use omnidrive_firmware::model::{self, ModelError, ModelPolicy, Slot};
use omnidrive_runtime::control::{CameraFrame, Policy};

#[test]
fn verified_model_decides_by_colour() {
    let blob = common::colour_model();
    let (info, arena) = model::verify(&blob, "t".as_ref(), 64, 48).unwrap();
    assert_eq!((info.input_width, info.input_height), (2, 2));
    assert_eq!(arena, 28);
    let mut p = ModelPolicy::new(&blob).unwrap();
    for (rgb, action) in [
        ([255, 0, 0], 0),
        ([0, 255, 0], 1),
        ([0, 0, 255], 2),
        ([0, 0, 0], 3),
    ] {
        let px = common::solid(64, 48, rgb);
        let d = p
            .decide(&omnidrive_wheel_control::time::Instant::ZERO, &CameraFrame {
                rgb: &px,
                width: 64,
                height: 48,
                sequence: 1,
                timestamp_us: 0,
            })
            .unwrap();
        assert_eq!(d.action, action, "{rgb:?}");
        assert!((d.probs.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }
}

#[test]
fn corrupt_active_falls_back_to_previous_and_both_bad_is_an_error() {
    let d = common::tmpdir("slots");
    let (active, prev) = (d.join("model.odm"), d.join("model.odm.prev"));
    let good = common::colour_model();
    std::fs::write(&prev, &good).unwrap();
    let mut bad = good.clone();
    let last = bad.len() - 1;
    bad[last] ^= 0xFF; // a weight byte: CRC mismatch
    std::fs::write(&active, &bad).unwrap();
    let b = model::load_with_fallback(&active, &prev, 64, 48).unwrap();
    assert_eq!(b.slot, Slot::Previous);
    assert_eq!(b.bytes, good);
    std::fs::write(&active, &good).unwrap();
    assert_eq!(
        model::load_with_fallback(&active, &prev, 64, 48)
            .unwrap()
            .slot,
        Slot::Active
    );
    std::fs::write(&active, b"not a model").unwrap();
    std::fs::remove_file(&prev).unwrap();
    let err = model::load_with_fallback(&active, &prev, 64, 48).unwrap_err();
    assert!(matches!(err, ModelError::NoUsableModel { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("model.odm") && msg.contains("cannot read"),
        "{msg}"
    );
}

#[test]
fn install_verifies_first_and_rotates_the_good_one_to_prev() {
    let d = common::tmpdir("install");
    let (active, prev) = (d.join("model.odm"), d.join("model.odm.prev"));
    let good = common::colour_model();
    std::fs::write(&active, &good).unwrap();
    // A corrupt candidate changes nothing.
    let mut bad = good.clone();
    bad[40] ^= 0x55;
    assert!(model::install(&bad, &active, &prev, 64, 48).is_err());
    assert_eq!(std::fs::read(&active).unwrap(), good);
    assert!(!prev.exists());
    // A good candidate: old active → prev, candidate → active.
    let info = model::install(&good, &active, &prev, 64, 48).unwrap();
    assert_eq!(info.input_width, 2);
    assert_eq!(std::fs::read(&prev).unwrap(), good);
    assert_eq!(std::fs::read(&active).unwrap(), good);
    // A bad active blob is not rotated over a good prev.
    std::fs::write(&active, b"garbage").unwrap();
    model::install(&good, &active, &prev, 64, 48).unwrap();
    assert_eq!(std::fs::read(&prev).unwrap(), good);
}
