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

/// The monotonic clock's path, deciding on arrival (the `ppoll` wait, the decision and
/// its `Set_Input_Vel` between ticks): no allocation either, counted on the firmware's
/// thread while a simulator thread serves the axes and the camera in real time.
#[test]
fn zero_allocations_deciding_on_arrival() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use omnidrive_firmware::config::{ClockMode, Config};
    use omnidrive_firmware::frame_source::shared::shared_frames;
    use omnidrive_firmware::runner::Runner;
    use omnidrive_firmware::transport::inproc::InProcessBus;
    use omnidrive_wheel_control::supervisor::State;

    let blob = colour_model();
    let text = common::config_text("fake", "monotonic")
        .replacen("motion = \"step\"", "motion = \"velocity\"", 1);
    let cfg = Config::parse(&text, std::path::Path::new("/tmp/m.toml")).unwrap();
    let control = common::model_loop(&blob, &cfg, CAM);
    let bus = InProcessBus::new(1024);
    let fw = bus.endpoint();
    let (camera, source) = shared_frames(CAM.0, CAM.1);
    let mut runner = Runner::new(control, fw, source, ClockMode::Monotonic, 10_000, CAM.0, CAM.1);
    let done = Arc::new(AtomicBool::new(false));
    let sim = common::serve_in_real_time(
        bus.endpoint(),
        camera,
        solid(CAM.0 as usize, CAM.1 as usize, [0, 0, 255]),
        done.clone(),
    );
    let stop = AtomicBool::new(false);
    // Warm-up: armed and a first decision taken (its log lines allocate).
    let t0 = std::time::Instant::now();
    while runner.stats().decided_on_arrival < 2 {
        assert!(t0.elapsed() < std::time::Duration::from_secs(60), "never armed and decided");
        runner.step(&stop).unwrap();
    }
    let before = runner.stats().decided_on_arrival;
    let (allocs, _, ticks) = counted(|| {
        let mut ticks = 0;
        while runner.stats().decided_on_arrival < before + 10 {
            let r = runner.step(&stop).unwrap();
            assert_eq!(r.state, State::Running);
            ticks += 1;
        }
        ticks
    });
    done.store(true, Ordering::Relaxed);
    sim.join().unwrap();
    assert!(ticks >= 10, "{ticks} ticks");
    assert_eq!(allocs, 0, "{allocs} heap allocations in {ticks} ticks and 10 decisions on arrival");
}
