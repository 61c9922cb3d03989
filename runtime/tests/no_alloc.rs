//! A counting global allocator proves that preprocessing and `run()` never touch the heap.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use omnidrive_runtime::{Frame, Isa, Model};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
static COUNTING: AtomicBool = AtomicBool::new(false);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::SeqCst) {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new: usize) -> *mut u8 {
        if COUNTING.load(Ordering::SeqCst) {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.realloc(ptr, layout, new) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Counts heap allocations made by `f` (this file has a single test, so no other thread
/// allocates meanwhile).
fn allocations(f: impl FnOnce()) -> usize {
    ALLOCS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    f();
    COUNTING.store(false, Ordering::SeqCst);
    ALLOCS.load(Ordering::SeqCst)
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
        let frame = Frame::rgb8(&frame_bytes, 640, 480);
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
