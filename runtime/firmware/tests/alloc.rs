//! No heap allocation after start-up: a counting global allocator around N ticks of the
//! real firmware loop (Runner + ControlLoop + the runtime engine running a model built
//! with the runtime's blob writer, in-process bus, in-process camera, fake ODrive axes).

mod common;

use common::counting::{Counting, counted};
use common::{CAM, Rig, colour_model, solid};

#[global_allocator]
static GLOBAL: Counting = Counting;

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
