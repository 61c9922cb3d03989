//! The V4L2 frame source against a real V4L2 driver: the kernel's `vivid` virtual
//! camera, in the VM of `tests/vm/run-in-vm` (`OMNIDRIVE_VM_MODULES=vivid`, run by
//! `scripts/test.d/67-v4l2-vm.sh` through `tests/v4l2/vivid.sh` with `--ignored`). A plain
//! `cargo test` reports it as ignored; run without a vivid device it fails. The suite also
//! greps for the line that proves it ran.
//!
//! vivid's default input is "Webcam 0" (discrete sizes 320×180, 640×360, 640×480, ...)
//! showing 75 % colour bars (white, yellow, cyan, green, magenta, red, blue, black, left
//! to right) with a text overlay in the top rows, so the bars are checked at mid-height.
#![cfg(feature = "v4l2")]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use omnidrive_firmware::frame_source::FrameSource;
use omnidrive_firmware::frame_source::FrameSourceError;
use omnidrive_firmware::frame_source::v4l2::{
    CameraFormat, PixelFormatChoice, V4l2Error, V4l2FrameSource, V4l2Options,
};

const W: u16 = 640;
const H: u16 = 480;
const FRAMES: usize = 20;

/// 75 % colour bars in full-range RGB (what BT.601 limited-range YUYV maps back to).
const BARS: [(&str, [u8; 3]); 8] = [
    ("white", [191, 191, 191]),
    ("yellow", [191, 191, 0]),
    ("cyan", [0, 191, 191]),
    ("green", [0, 191, 0]),
    ("magenta", [191, 0, 191]),
    ("red", [191, 0, 0]),
    ("blue", [0, 0, 191]),
    ("black", [0, 0, 0]),
];
const BAR_TOLERANCE: i32 = 24;

fn vivid_device() -> Option<PathBuf> {
    let dev = PathBuf::from(
        std::env::var("OMNIDRIVE_V4L2_DEVICE").unwrap_or_else(|_| "/dev/video0".into()),
    );
    let name = dev.file_name()?.to_str()?.to_owned();
    let driver_name =
        std::fs::read_to_string(format!("/sys/class/video4linux/{name}/name")).ok()?;
    println!("{}: {}", dev.display(), driver_name.trim());
    driver_name.contains("vivid").then_some(dev)
}

fn opts(dev: &Path, w: u16, h: u16, pf: PixelFormatChoice) -> V4l2Options {
    V4l2Options {
        device: dev.to_path_buf(),
        pixel_format: pf,
        first_frame_timeout: Duration::from_secs(20),
        ..V4l2Options::new(w, h)
    }
}

struct Capture {
    sequences: Vec<u64>,
    timestamps: Vec<u64>,
    last_rgb: Vec<u8>,
    empty_poll_max: Duration,
    frame_poll_max: Duration,
}

/// Polls (never blocking) until `n` frames arrived.
fn capture(src: &mut V4l2FrameSource, n: usize) -> Capture {
    let mut c = Capture {
        sequences: vec![],
        timestamps: vec![],
        last_rgb: vec![],
        empty_poll_max: Duration::ZERO,
        frame_poll_max: Duration::ZERO,
    };
    let end = Instant::now() + Duration::from_secs(60);
    while c.sequences.len() < n {
        assert!(
            Instant::now() < end,
            "only {} frames in 60 s",
            c.sequences.len()
        );
        let t = Instant::now();
        let got = src.poll(0).expect("poll");
        let dt = t.elapsed();
        match got {
            Some(v) => {
                c.frame_poll_max = c.frame_poll_max.max(dt);
                assert_eq!((v.meta.width, v.meta.height), (W, H));
                assert_eq!(v.rgb.len(), W as usize * H as usize * 3);
                c.sequences.push(v.meta.sequence);
                c.timestamps.push(v.meta.timestamp_us);
                c.last_rgb.clear();
                c.last_rgb.extend_from_slice(v.rgb);
            }
            None => {
                c.empty_poll_max = c.empty_poll_max.max(dt);
                std::thread::sleep(Duration::from_millis(2));
            }
        }
    }
    c
}

/// Mean colour of a 16×16 patch centred on bar `i` at mid-height.
fn bar_colour(rgb: &[u8], i: usize) -> [u8; 3] {
    let (w, h) = (W as usize, H as usize);
    let cx = (2 * i + 1) * w / 16;
    let cy = h / 2;
    let mut sum = [0u64; 3];
    for y in cy - 8..cy + 8 {
        for x in cx - 8..cx + 8 {
            for c in 0..3 {
                sum[c] += rgb[(y * w + x) * 3 + c] as u64;
            }
        }
    }
    sum.map(|s| (s / 256) as u8)
}

fn check_bars(rgb: &[u8], label: &str) -> i32 {
    let mut worst = 0;
    for (i, (name, want)) in BARS.iter().enumerate() {
        let got = bar_colour(rgb, i);
        let err = got
            .iter()
            .zip(want)
            .map(|(a, b)| (*a as i32 - *b as i32).abs())
            .max()
            .unwrap_or(0);
        println!("{label}: bar {i} {name}: got {got:?}, expected {want:?} (max error {err})");
        worst = worst.max(err);
    }
    assert!(
        worst <= BAR_TOLERANCE,
        "{label}: colour bars off by up to {worst} levels (tolerance {BAR_TOLERANCE})"
    );
    worst
}

fn channel_stddev(rgb: &[u8], c: usize) -> f64 {
    let n = (rgb.len() / 3) as f64;
    let mean = rgb
        .iter()
        .skip(c)
        .step_by(3)
        .map(|&v| v as f64)
        .sum::<f64>()
        / n;
    (rgb.iter()
        .skip(c)
        .step_by(3)
        .map(|&v| (v as f64 - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
}

fn check_capture(c: &Capture, label: &str) {
    assert_eq!(c.sequences.len(), FRAMES);
    for w in c.sequences.windows(2) {
        assert!(w[1] > w[0], "{label}: sequence {} then {}", w[0], w[1]);
    }
    for w in c.timestamps.windows(2) {
        assert!(w[1] >= w[0], "{label}: timestamp {} then {}", w[0], w[1]);
    }
    assert!(c.timestamps[0] > 0, "{label}: zero timestamp");
    for ch in 0..3 {
        let sd = channel_stddev(&c.last_rgb, ch);
        assert!(
            sd > 40.0,
            "{label}: channel {ch} std dev {sd:.1}: image nearly constant"
        );
    }
    let span_ms = (c.timestamps[FRAMES - 1] - c.timestamps[0]) as f64 / 1e3;
    println!(
        "{label}: {FRAMES} frames, sequences {}..={} (gaps {}), {:.1} fps by driver timestamps, poll max {:.2} ms with a frame, {:.3} ms without",
        c.sequences[0],
        c.sequences[FRAMES - 1],
        c.sequences[FRAMES - 1] - c.sequences[0] + 1 - FRAMES as u64,
        (FRAMES - 1) as f64 / (span_ms / 1e3),
        c.frame_poll_max.as_secs_f64() * 1e3,
        c.empty_poll_max.as_secs_f64() * 1e3,
    );
}

/// Presses vivid's "Disconnect" button control (it emulates a USB unplug).
fn vivid_disconnect(dev: &Path) -> bool {
    let Ok(d) = v4l::Device::with_path(dev) else {
        return false;
    };
    let Ok(ctrls) = d.query_controls() else {
        return false;
    };
    let Some(c) = ctrls.iter().find(|c| c.name == "Disconnect") else {
        return false;
    };
    d.set_control(v4l::control::Control {
        id: c.id,
        value: v4l::control::Value::None,
    })
    .is_ok()
}

#[test]
#[ignore = "needs a vivid V4L2 camera: scripts/test.d/67-v4l2-vm.sh runs it in the VM"]
fn vivid_camera_end_to_end() {
    let Some(dev) = vivid_device() else {
        panic!("no vivid camera: run inside OMNIDRIVE_VM_MODULES=vivid tests/vm/run-in-vm (scripts/test.d/67-v4l2-vm.sh)");
    };

    // Errors first (the device is free between opens).
    let err = V4l2FrameSource::open(&opts(
        Path::new("/dev/video99"),
        W,
        H,
        PixelFormatChoice::Auto,
    ))
    .unwrap_err();
    assert!(matches!(err, V4l2Error::NoDevice { .. }), "{err:?}");
    println!("no device: {err}");
    let err = V4l2FrameSource::open(&opts(&dev, 224, 224, PixelFormatChoice::Auto)).unwrap_err();
    assert!(
        matches!(
            err,
            V4l2Error::SizeMismatch {
                width: 224,
                height: 224,
                ..
            }
        ),
        "{err:?}"
    );
    println!("size mismatch: {err}");
    let err = V4l2FrameSource::open(&opts(&dev, W, H, PixelFormatChoice::Mjpeg)).unwrap_err();
    assert!(
        matches!(err, V4l2Error::NoSupportedFormat { .. }),
        "{err:?}"
    );
    println!("forced MJPEG: {err}");
    // vivid's second node is its video output: not a capture device.
    let out = dev.with_file_name("video1");
    if std::fs::read_to_string("/sys/class/video4linux/video1/name")
        .is_ok_and(|n| n.contains("vivid") && n.contains("out"))
    {
        let err = V4l2FrameSource::open(&opts(&out, W, H, PixelFormatChoice::Auto)).unwrap_err();
        assert!(matches!(err, V4l2Error::NotCapture { .. }), "{err:?}");
        println!("output node: {err}");
    }

    // YUYV (auto), then RGB24 (forced): same bars within tolerance.
    let mut yuyv = V4l2FrameSource::open(&opts(&dev, W, H, PixelFormatChoice::Auto)).unwrap();
    assert_eq!(yuyv.negotiated().format, CameraFormat::Yuyv);
    println!("negotiated (auto): {}", yuyv.negotiated());
    let c = capture(&mut yuyv, FRAMES);
    check_capture(&c, "YUYV");
    let yuyv_err = check_bars(&c.last_rgb, "YUYV");
    drop(yuyv);
    let mut rgb = V4l2FrameSource::open(&opts(&dev, W, H, PixelFormatChoice::Rgb24)).unwrap();
    assert_eq!(rgb.negotiated().format, CameraFormat::Rgb24);
    println!("negotiated (rgb24): {}", rgb.negotiated());
    let c2 = capture(&mut rgb, FRAMES);
    check_capture(&c2, "RGB24");
    let rgb_err = check_bars(&c2.last_rgb, "RGB24");
    let mut diff = 0i32;
    for i in 0..BARS.len() {
        let (a, b) = (bar_colour(&c.last_rgb, i), bar_colour(&c2.last_rgb, i));
        for k in 0..3 {
            diff = diff.max((a[k] as i32 - b[k] as i32).abs());
        }
    }
    println!(
        "vivid: YUYV and RGB24 captured {FRAMES} frames each; bar error vs 75% bars: YUYV {yuyv_err}, RGB24 {rgb_err} levels; YUYV vs RGB24 bars differ by at most {diff} levels"
    );
    assert!(
        diff <= 8,
        "YUYV→RGB and the driver's RGB24 differ by {diff} levels"
    );

    // Unplug at run time: errors per poll, no panic.
    if vivid_disconnect(&dev) {
        let end = Instant::now() + Duration::from_secs(5);
        let mut errors = 0;
        let mut unplugged = false;
        while Instant::now() < end && errors < 3 {
            match rgb.poll(0) {
                Ok(_) => std::thread::sleep(Duration::from_millis(5)),
                Err(e) => {
                    errors += 1;
                    unplugged |= matches!(e, FrameSourceError::Camera(V4l2Error::Unplugged));
                    println!("after disconnect: {e}");
                }
            }
        }
        assert!(
            unplugged && errors == 3,
            "disconnect: {errors} errors, unplugged={unplugged}"
        );
        drop(rgb);
        println!("vivid: disconnect -> Unplugged errors, no panic");
    } else {
        println!("vivid: no Disconnect control, unplug not tested");
    }
}
