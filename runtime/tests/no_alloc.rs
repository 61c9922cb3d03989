//! A counting global allocator proves that preprocessing and `run()` never touch the heap.

mod common;

// The firmware's counting allocator (one implementation for both crates): it counts on
// the measuring thread only, so the test harness's own threads cannot add to the count.
#[path = "../firmware/tests/common/counting.rs"]
mod counting;

use counting::{Counting, counted};
use omnidrive_runtime::{Image, Isa, Model};

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Heap allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    counted(f).0
}

#[test]
fn load_preprocess_and_run_allocate_nothing() {
    let blob = common::discorl_net(64, 16, true, 5).blob(&["+x", "-x", "+y", "-y"]);
    let mut arena = vec![0.0f32; 1 << 20];
    let frame_bytes: Vec<u8> = (0..640 * 480 * 3).map(|i| (i % 251) as u8).collect();
    // Warm up std's one-time lazy state (CPU feature detection cache) outside the count.
    let _ = Isa::detect();
    let mut out = None;
    let n = allocations(|| {
        let model = Model::load(&blob).expect("valid blob");
        let frame = Image::rgb8(&frame_bytes, 640, 480);
        for isa in Isa::ALL {
            if isa.available() {
                model.preprocess(&frame, &mut arena).expect("frame ok");
                out = Some(model.run_with_isa(isa, &mut arena).expect("runs"));
            }
        }
        let _ = model.infer(&frame, &mut arena).expect("infer");
        let _ = model.run(&mut []).unwrap_err(); // error paths too
    });
    assert!(out.is_some());
    assert_eq!(n, 0, "heap allocations inside load/preprocess/run");
    // The counter works: a Vec allocates.
    assert!(allocations(|| drop(std::hint::black_box(vec![1u8; 16]))) >= 1);
}
