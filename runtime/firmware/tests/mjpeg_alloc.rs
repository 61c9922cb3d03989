//! What the camera conversions cost on the heap, per frame: YUYV and RGB24 nothing;
//! MJPEG whatever `zune-jpeg` allocates inside one decode (it has no API to reuse its
//! buffers), measured here with a counting global allocator on a 640×480 frame and
//! documented on `MjpegDecoder`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use omnidrive_firmware::frame_source::v4l2::convert::{MjpegDecoder, rgb24_to_rgb, yuyv_to_rgb};

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
            BYTES.fetch_add(layout.size() as u64, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
            BYTES.fetch_add(new_size as u64, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// (allocations, bytes) made by `f`.
fn counted(f: impl FnOnce()) -> (u64, u64) {
    ALLOCS.store(0, Ordering::Relaxed);
    BYTES.store(0, Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    (
        ALLOCS.load(Ordering::Relaxed),
        BYTES.load(Ordering::Relaxed),
    )
}

#[test]
fn per_frame_heap_cost_of_each_format() {
    let (w, h) = (640u32, 480u32);
    let n = (w * h * 3) as usize;
    let mut dst = vec![0u8; n];
    let yuyv: Vec<u8> = (0..w * h * 2).map(|i| (i * 7 % 251) as u8).collect();
    let rgb: Vec<u8> = (0..n).map(|i| (i % 253) as u8).collect();
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x % 256) as u8, (y % 256) as u8, ((x ^ y) % 256) as u8])
    });
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 85)
        .encode_image(&img)
        .unwrap();
    let dec = MjpegDecoder::new();

    let (a, _) = counted(|| yuyv_to_rgb(&yuyv, w, h, w * 2, &mut dst).unwrap());
    assert_eq!(a, 0, "YUYV conversion allocated");
    let (a, _) = counted(|| rgb24_to_rgb(&rgb, w, h, w * 3, &mut dst).unwrap());
    assert_eq!(a, 0, "RGB24 copy allocated");

    let mut per_frame = vec![];
    for _ in 0..3 {
        per_frame.push(counted(|| dec.decode_into(&jpeg, w, h, &mut dst).unwrap()));
    }
    let (allocs, bytes) = per_frame[2];
    println!(
        "MJPEG 640x480 ({} bytes of JPEG): {allocs} allocations, {bytes} bytes per decode (frames 1-3: {per_frame:?}); YUYV and RGB24: 0",
        jpeg.len()
    );
    // Same cost every frame (nothing grows with the stream), a handful of blocks (4,
    // 32 KiB measured with zune-jpeg 0.5.15), far below a frame's 900 KiB: the decoder
    // keeps MCU rows, not whole planes.
    assert!(per_frame.windows(2).all(|p| p[0] == p[1]), "{per_frame:?}");
    assert!(allocs <= 16, "{allocs} allocations per MJPEG frame");
    assert!(bytes <= 256 * 1024, "{bytes} bytes per MJPEG frame");
}
