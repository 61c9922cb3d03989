//! What the camera conversions cost on the heap, per frame: YUYV and RGB24 nothing;
//! MJPEG whatever `zune-jpeg` allocates inside one decode (it has no API to reuse its
//! buffers), measured here with a counting global allocator on a 640×480 frame and
//! documented on `MjpegDecoder`.

mod common;

use common::counting::{Counting, counted};
use omnidrive_firmware::frame_source::v4l2::convert::{MjpegDecoder, rgb24_to_rgb, yuyv_to_rgb};

#[global_allocator]
static GLOBAL: Counting = Counting;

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

    let (a, _, _) = counted(|| yuyv_to_rgb(&yuyv, w, h, w * 2, &mut dst).unwrap());
    assert_eq!(a, 0, "YUYV conversion allocated");
    let (a, _, _) = counted(|| rgb24_to_rgb(&rgb, w, h, w * 3, &mut dst).unwrap());
    assert_eq!(a, 0, "RGB24 copy allocated");

    let mut per_frame = vec![];
    for _ in 0..3 {
        let (allocs, bytes, _) = counted(|| dec.decode_into(&jpeg, w, h, &mut dst).unwrap());
        per_frame.push((allocs, bytes));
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
