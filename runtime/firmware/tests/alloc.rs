//! No heap allocation after start-up: a counting global allocator around N ticks of the
//! real firmware loop (Runner + ControlLoop + the runtime engine running a model built
//! with the runtime's blob writer, in-process bus, in-process camera, fake ODrive axes).

mod common;

use common::counting::{Counting, counted};
use common::{CAM, Rig, colour_model, solid};

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The counter counts: without this, a broken counter would make every "0 allocations"
/// below pass.
#[test]
fn the_counter_sees_an_allocation() {
    let (allocs, bytes, v) = counted(|| vec![0u8; 8]);
    assert!(allocs >= 1 && bytes >= 8, "counted {allocs} allocations, {bytes} bytes for vec![0u8; 8]");
    drop(v);
    let (allocs, _, ()) = counted(|| ());
    assert_eq!(allocs, 0);
}

/// The same loop with the bundled student (models/student.odm: its conv, pool and dense
/// layers, per-frame normalisation, the 64×48 → 64×64 resize), not only the tiny colour
/// model.
#[test]
fn zero_allocations_per_control_tick_with_the_bundled_student() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/student.odm");
    let blob = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e} (the bundled student is in git)"));
    let frames: Vec<Vec<u8>> = [[200, 60, 40], [40, 160, 60], [30, 40, 200], [220, 210, 90]]
        .iter()
        .map(|&c| solid(CAM.0 as usize, CAM.1 as usize, c))
        .collect();
    let mut rig = Rig::new(&blob, "step");
    rig.arm();
    for i in 0..20 {
        rig.step((i % 5 == 0).then_some(&frames[0][..]));
    }
    const N: u32 = 400;
    let mut decisions = 0;
    let (allocs, _, ()) = counted(|| {
        for i in 0..N {
            let frame = &frames[(i / 40) as usize % frames.len()][..];
            decisions += rig.step((i % 5 == 0).then_some(frame)).decision.is_some() as u32;
        }
    });
    assert_eq!(decisions, N / 5, "every frame ran the student");
    assert_eq!(allocs, 0, "{allocs} heap allocations in {N} ticks with the bundled student");
}

#[test]
fn zero_allocations_per_control_tick() {
    let blob = colour_model();
    let red = solid(CAM.0 as usize, CAM.1 as usize, [255, 0, 0]);
    let blue = solid(CAM.0 as usize, CAM.1 as usize, [0, 0, 255]);
    for motion in ["step", "velocity"] {
        let mut rig = Rig::new(&blob, motion);
        rig.arm();
        // Warm-up (first status period, first decision).
        for i in 0..20 {
            rig.step((i % 5 == 0).then_some(&red[..]));
        }
        const N: u32 = 1000;
        let mut decisions = 0;
        let mut setpoint_ticks = 0;
        let (allocs, _, ()) = counted(|| {
            for i in 0..N {
                let frame = match (i / 100) % 2 {
                    0 => &red[..],
                    _ => &blue[..],
                };
                let r = rig.step((i % 5 == 0).then_some(frame));
                decisions += r.decision.is_some() as u32;
                setpoint_ticks += (r.setpoints.iter().any(|v| *v != 0.0)) as u32;
            }
        });
        println!(
            "{motion}: {N} ticks, {decisions} decisions, {setpoint_ticks} driving ticks, {allocs} allocations"
        );
        println!(
            "sizes: ControlLoop<ModelPolicy> {} B, OutFrames {} B, Runner {} B; heap, allocated at start-up: camera buffer {} B, arena {} B",
            std::mem::size_of::<
                omnidrive_runtime::control::ControlLoop<omnidrive_firmware::model::ModelPolicy<'_>>,
            >(),
            std::mem::size_of::<omnidrive_runtime::control::OutFrames>(),
            std::mem::size_of_val(&rig.runner),
            CAM.0 as usize * CAM.1 as usize * 3,
            rig.runner.control.policy().arena_bytes(),
        );
        assert_eq!(decisions, N / 5, "every frame ran the model");
        assert!(
            setpoint_ticks > N / 2,
            "the robot was driving ({setpoint_ticks} ticks)"
        );
        assert_eq!(
            allocs, 0,
            "{motion}: {allocs} heap allocations in {N} ticks"
        );
    }
}
