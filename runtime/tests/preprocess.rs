//! Image preprocessing: exact box resize, crop, transpose, channel order, normalisation and
//! frame errors.

use omnidrive_runtime::format::*;
use omnidrive_runtime::preprocess::{Image, ImageError, MAX_IMAGE_SIDE, preprocess};

fn frame_bytes(w: usize, h: usize, f: impl Fn(usize, usize, usize) -> u8) -> Vec<u8> {
    let mut v = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            for k in 0..3 {
                v[(y * w + x) * 3 + k] = f(x, y, k);
            }
        }
    }
    v
}

#[test]
fn identity_size_is_exact_and_transpose_swaps_axes() {
    let (w, h) = (7, 5);
    let px = |x: usize, y: usize, k: usize| (x * 31 + y * 7 + k * 80) as u8;
    let data = frame_bytes(w, h, px);
    let frame = Image::rgb8(&data, w, h);
    let mut spec = InputSpec::rgb(h as u32, w as u32, Normalisation::Raw255);
    let mut out = vec![0.0; w * h * 3];
    preprocess(&spec, &frame, &mut out).unwrap();
    for y in 0..h {
        for x in 0..w {
            for k in 0..3 {
                assert_eq!(out[(y * w + x) * 3 + k], px(x, y, k) as f32);
            }
        }
    }
    spec.transpose_hw = true; // tensor rows = image columns
    preprocess(&spec, &frame, &mut out).unwrap();
    for y in 0..h {
        for x in 0..w {
            for k in 0..3 {
                assert_eq!(out[(x * h + y) * 3 + k], px(x, y, k) as f32);
            }
        }
    }
}

#[test]
fn downscale_is_the_area_mean() {
    // 6x4 → 3x2: each output pixel is the mean of a 2x2 block.
    let px = |x: usize, y: usize, k: usize| ((x * 40 + y * 9 + k) % 256) as u8;
    let data = frame_bytes(6, 4, px);
    let spec = InputSpec::rgb(2, 3, Normalisation::Raw255);
    let mut out = vec![0.0; 2 * 3 * 3];
    preprocess(&spec, &Image::rgb8(&data, 6, 4), &mut out).unwrap();
    for oy in 0..2 {
        for ox in 0..3 {
            for k in 0..3 {
                let s: u32 = (0..2)
                    .flat_map(|dy| (0..2).map(move |dx| (dx, dy)))
                    .map(|(dx, dy)| px(2 * ox + dx, 2 * oy + dy, k) as u32)
                    .sum();
                assert_eq!(out[(oy * 3 + ox) * 3 + k], s as f32 / 4.0);
            }
        }
    }
    // Non-integer ratio 5 → 2: pixel 0 covers source [0, 2.5): weights 1, 1, 0.5 (÷ 2.5).
    let data = frame_bytes(5, 1, |x, _, _| [10, 20, 30, 40, 50][x]);
    let spec = InputSpec::rgb(1, 2, Normalisation::Raw255);
    let mut out = vec![0.0; 6];
    preprocess(&spec, &Image::rgb8(&data, 5, 1), &mut out).unwrap();
    assert!(
        (out[0] - (10.0 + 20.0 + 15.0) / 2.5).abs() < 1e-5,
        "{}",
        out[0]
    );
    assert!(
        (out[3] - (15.0 + 40.0 + 50.0) / 2.5).abs() < 1e-5,
        "{}",
        out[3]
    );
}

#[test]
fn centre_crop_bgr_and_imagenet() {
    // 8x4 frame, centre square = columns 2..6; mark those columns.
    let px = |x: usize, _y: usize, k: usize| {
        if (2..6).contains(&x) {
            [200, 100, 50][k]
        } else {
            0
        }
    };
    let data = frame_bytes(8, 4, px);
    let mut spec = InputSpec::rgb(2, 2, Normalisation::Unit);
    spec.crop = Crop::CentreSquare;
    spec.channel_order = ChannelOrder::Bgr;
    let mut out = vec![0.0; 12];
    preprocess(&spec, &Image::rgb8(&data, 8, 4), &mut out).unwrap();
    for p in out.chunks(3) {
        assert_eq!(p, &[50.0 / 255.0, 100.0 / 255.0, 200.0 / 255.0]);
    }
    spec.channel_order = ChannelOrder::Rgb;
    spec.normalisation = Normalisation::IMAGENET;
    preprocess(&spec, &Image::rgb8(&data, 8, 4), &mut out).unwrap();
    let want = [
        (200.0 / 255.0 - 0.485) / 0.229,
        (100.0 / 255.0 - 0.456) / 0.224,
        (50.0 / 255.0 - 0.406) / 0.225,
    ];
    for p in out.chunks(3) {
        for k in 0..3 {
            assert!((p[k] - want[k]).abs() < 1e-6);
        }
    }
}

#[test]
fn strided_frames_skip_padding_bytes() {
    let (w, h, stride) = (3, 2, 16);
    let mut data = vec![255u8; stride * (h - 1) + 3 * w];
    for y in 0..h {
        for x in 0..3 * w {
            data[y * stride + x] = (y * 10 + x) as u8;
        }
    }
    let spec = InputSpec::rgb(2, 3, Normalisation::Raw255);
    let mut out = vec![0.0; 18];
    preprocess(
        &spec,
        &Image {
            data: &data,
            width: w,
            height: h,
            stride,
        },
        &mut out,
    )
    .unwrap();
    for y in 0..h {
        for x in 0..3 * w {
            assert_eq!(out[y * 9 + x], (y * 10 + x) as f32);
        }
    }
}

#[test]
fn wrong_frames_are_typed_errors() {
    let spec = InputSpec::rgb(2, 2, Normalisation::Unit);
    let mut out = vec![0.0; 12];
    let data = vec![0u8; 100];
    let e = |f: Image<'_>, out: &mut [f32]| preprocess(&spec, &f, out).unwrap_err();
    assert_eq!(
        e(Image::rgb8(&data, 0, 4), &mut out),
        ImageError::BadSize {
            width: 0,
            height: 4
        }
    );
    assert_eq!(
        e(Image::rgb8(&data, MAX_IMAGE_SIDE + 1, 1), &mut out),
        ImageError::BadSize {
            width: MAX_IMAGE_SIDE + 1,
            height: 1
        }
    );
    assert_eq!(
        e(
            Image {
                data: &data,
                width: 4,
                height: 2,
                stride: 11
            },
            &mut out
        ),
        ImageError::StrideTooSmall {
            stride: 11,
            min: 12
        }
    );
    assert_eq!(
        e(Image::rgb8(&data, 6, 6), &mut out),
        ImageError::BufferTooSmall {
            needed: 108,
            got: 100
        }
    );
    assert_eq!(
        e(
            Image {
                data: &data,
                width: 1,
                height: 3,
                stride: usize::MAX / 2
            },
            &mut out
        ),
        ImageError::BufferTooSmall {
            needed: usize::MAX,
            got: 100
        }
    );
    let mut short = vec![0.0; 11];
    assert_eq!(
        e(Image::rgb8(&data, 2, 2), &mut short),
        ImageError::OutputSize {
            needed: 12,
            got: 11
        }
    );
    assert!(
        ImageError::BufferTooSmall { needed: 1, got: 0 }
            .to_string()
            .contains("RGB24")
    );
}

#[test]
fn model_infer_preprocesses_then_runs() {
    let blob = {
        let net = common_net();
        net.blob(&["a", "b"])
    };
    let model = omnidrive_runtime::Model::load(&blob).unwrap();
    let mut arena = vec![0.0; model.required_arena_len()];
    let data = frame_bytes(20, 10, |x, y, k| (x * 11 + y * 3 + k * 50) as u8);
    let frame = Image::rgb8(&data, 20, 10);
    let a = model.infer(&frame, &mut arena).unwrap();
    model.preprocess(&frame, &mut arena).unwrap();
    let b = model.run(&mut arena).unwrap();
    assert_eq!(a, b);
    let bad = Image::rgb8(&data[..10], 20, 10);
    assert!(matches!(
        model.infer(&bad, &mut arena),
        Err(omnidrive_runtime::RunError::Image(
            ImageError::BufferTooSmall { .. }
        ))
    ));
}

mod common;
fn common_net() -> common::Net {
    let mut spec = InputSpec::rgb(5, 5, Normalisation::IMAGENET);
    spec.crop = Crop::CentreSquare;
    let mut n = common::Net::new(spec, 5);
    n.conv(4, [3, 3], [1, 1], [1; 4], true, true, None)
        .flatten(FlattenOrder::Chw)
        .dense(2, false);
    n
}

#[test]
fn upscale_is_a_box_filter_and_any_size_is_accepted() {
    // 2 → 3 columns: output 0 = p0, output 1 = mean(p0, p1) (equal 1/3 overlaps), output 2 = p1.
    let data = frame_bytes(2, 1, |x, _, _| [30, 90][x]);
    let spec = InputSpec::rgb(1, 3, Normalisation::Raw255);
    let mut out = vec![0.0; 9];
    preprocess(&spec, &Image::rgb8(&data, 2, 1), &mut out).unwrap();
    assert_eq!([out[0], out[3], out[6]], [30.0, 60.0, 90.0]);
    // Constant frames of odd sizes stay constant through crop + resize (weights sum to 1).
    let mut spec = InputSpec::rgb(7, 5, Normalisation::Raw255);
    for crop in [Crop::None, Crop::CentreSquare] {
        spec.crop = crop;
        for (w, h) in [(1, 1), (3, 997), (641, 479), (13, 2)] {
            let data = vec![123u8; w * h * 3];
            let mut out = vec![0.0; 7 * 5 * 3];
            preprocess(&spec, &Image::rgb8(&data, w, h), &mut out).unwrap();
            assert!(out.iter().all(|&v| (v - 123.0).abs() < 1e-4), "{w}x{h} {crop:?}");
        }
    }
}

#[test]
fn per_frame_normalisation_standardises_each_channel() {
    let (w, h) = (9, 6);
    let px = |x: usize, y: usize, k: usize| ((x * 23 + y * 41 + k * 70) % 200 + 20) as u8;
    let data = frame_bytes(w, h, px);
    let spec = InputSpec::rgb(h as u32, w as u32, Normalisation::PER_FRAME);
    let mut out = vec![0.0; w * h * 3];
    preprocess(&spec, &Image::rgb8(&data, w, h), &mut out).unwrap();
    let n = (w * h) as f64;
    for k in 0..3 {
        let raw: Vec<f64> = (0..w * h).map(|i| data[i * 3 + k] as f64).collect();
        let mean = raw.iter().sum::<f64>() / n;
        let std = (raw.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        for i in 0..w * h {
            let want = (raw[i] - mean) / (std + 1.0);
            assert!((out[i * 3 + k] as f64 - want).abs() < 1e-5, "channel {k} pixel {i}: {} vs {want}", out[i * 3 + k]);
        }
        // mean 0, standard deviation σ/(σ+1)
        let m: f64 = (0..w * h).map(|i| out[i * 3 + k] as f64).sum::<f64>() / n;
        assert!(m.abs() < 1e-6, "channel {k} mean {m}");
    }
}

#[test]
fn per_frame_normalisation_removes_exposure_and_white_balance() {
    // The same scene under half the light and a warmer white balance (R ×0.75, B ×0.5) and
    // a black-level offset: with a negligible eps the model input is the same.
    let (w, h) = (8, 8);
    let scene = |x: usize, y: usize, k: usize| ((x * 29 + y * 13 + k * 50) % 60 * 4) as u8;
    let gain = [0.5, 0.75, 0.25];
    let bright = frame_bytes(w, h, scene);
    let dim = frame_bytes(w, h, |x, y, k| (scene(x, y, k) as f32 * gain[k]) as u8 + 10);
    let spec = InputSpec::rgb(4, 4, Normalisation::PerFrame { eps: 1e-6 });
    let (mut a, mut b) = (vec![0.0; 48], vec![0.0; 48]);
    preprocess(&spec, &Image::rgb8(&bright, w, h), &mut a).unwrap();
    preprocess(&spec, &Image::rgb8(&dim, w, h), &mut b).unwrap();
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!((x - y).abs() < 1e-4, "element {i}: {x} vs {y}");
    }
    // A flat frame stays finite: all zeros.
    let flat = vec![77u8; w * h * 3];
    preprocess(&InputSpec::rgb(4, 4, Normalisation::PER_FRAME), &Image::rgb8(&flat, w, h), &mut a).unwrap();
    assert!(a.iter().all(|v| *v == 0.0));
}

/// The area mean of output pixel `(ox, oy)` computed independently, in f64 source
/// coordinates: output pixel `o` of `n_out` covers `[o·n_in/n_out, (o+1)·n_in/n_out)`.
fn reference_box(data: &[u8], w: usize, h: usize, ow: usize, oh: usize, ox: usize, oy: usize, k: usize) -> f64 {
    let span = |o: usize, n_in: usize, n_out: usize| {
        (o as f64 * n_in as f64 / n_out as f64, (o + 1) as f64 * n_in as f64 / n_out as f64)
    };
    let (xa, xb) = span(ox, w, ow);
    let (ya, yb) = span(oy, h, oh);
    let mut acc = 0.0;
    for y in ya.floor() as usize..(yb.ceil() as usize).min(h) {
        let wy = (y as f64 + 1.0).min(yb) - (y as f64).max(ya);
        for x in xa.floor() as usize..(xb.ceil() as usize).min(w) {
            let wx = (x as f64 + 1.0).min(xb) - (x as f64).max(xa);
            acc += wy * wx * data[(y * w + x) * 3 + k] as f64;
        }
    }
    acc / ((xb - xa) * (yb - ya))
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    /// Any frame and output size, down- or upscaled, narrow chunks, wide chunks and output
    /// pixels wider than the column scratch (> 256:1): the box filter's area mean.
    #[test]
    fn resize_is_the_area_mean_for_any_sizes(
        w in 1usize..700, h in 1usize..40, ow in 1usize..70, oh in 1usize..9, seed in 0u64..1000,
    ) {
        let data = frame_bytes(w, h, |x, y, k| ((x as u64 * 2654435761 ^ y as u64 * 40503 ^ k as u64 * 977 ^ seed) % 256) as u8);
        let spec = InputSpec::rgb(oh as u32, ow as u32, Normalisation::Raw255);
        let mut out = vec![0.0; oh * ow * 3];
        preprocess(&spec, &Image::rgb8(&data, w, h), &mut out).unwrap();
        for oy in 0..oh {
            for ox in 0..ow {
                for k in 0..3 {
                    let want = reference_box(&data, w, h, ow, oh, ox, oy, k);
                    let got = out[(oy * ow + ox) * 3 + k] as f64;
                    proptest::prop_assert!((got - want).abs() <= 1e-4 * want.max(1.0),
                        "{w}x{h} -> {ow}x{oh} at ({ox}, {oy}, {k}): {got} vs {want}");
                }
            }
        }
    }
}
