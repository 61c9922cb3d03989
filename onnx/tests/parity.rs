//! End-to-end parity: ONNX → compile → runtime (the firmware's path: frame preprocessing +
//! inference) against reference logits.
//!
//! * Always: a tiny generated student (built in Rust, see `common`) on the runtime vs the
//!   `f64` reference interpreter of the unfolded graph.
//! * With `../shared/discorl` present: the published DisCoRL student, exported from its
//!   pickle by `python -m omnidrive.export` (both input normalisations, robotics-rl-srl
//!   transpose), on the runtime (and tract with `--features tract`) vs
//!   `reference_io.npz`. Skips with a printed reason only when `../shared/discorl` is absent.
//!
//! The ONNX files come from `$OMNIDRIVE_PARITY_DIR` when set (scripts/test.d/40-export-parity.sh
//! exports them once), else this test runs the exporter from the venv itself.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use omnidrive_onnx::frames::{self, compare, noise_frames, widen};
use omnidrive_onnx::run::{run_reference, run_runtime};
use omnidrive_onnx::{CompileOptions, compile_onnx};

const REL: f64 = 1e-4;
const ABS: f64 = 1e-3;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

fn discorl() -> Option<PathBuf> {
    let d = std::env::var_os("OMNIDRIVE_DISCORL").map(PathBuf::from).unwrap_or_else(|| workspace().join("../shared/discorl"));
    if d.join("distillation_model.pkl").exists() && d.join("reference_io.npz").exists() {
        Some(d)
    } else {
        cannot_run(&format!("the DisCoRL reference artifacts are not at {} (../shared/discorl, or set OMNIDRIVE_DISCORL)", d.display()));
        None
    }
}

/// A check that cannot run on this machine: a failure under `CI=true` (`.ci/run` sets it;
/// CI has every input), otherwise a NOT RUN line on stderr (`--nocapture` shows it).
fn cannot_run(why: &str) {
    assert!(std::env::var("CI").as_deref() != Ok("true"), "CI=true but the check cannot run: {why}");
    eprintln!("NOT RUN: {why}");
}

fn python() -> PathBuf {
    std::env::var_os("OMNIDRIVE_PYTHON").map(PathBuf::from).unwrap_or_else(|| workspace().join(".venv/bin/python"))
}

/// Exports (once per test binary) the DisCoRL student for `norm` and returns the ONNX path;
/// `None` (after [`cannot_run`]) without the venv's python that exports it.
fn exported(norm: &str, discorl: &Path) -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("OMNIDRIVE_PARITY_DIR") {
        let p = PathBuf::from(dir).join(format!("discorl_{norm}.onnx"));
        assert!(p.exists(), "{} missing: run scripts/test.d/40-export-parity.sh", p.display());
        return Some(p);
    }
    if !python().exists() {
        cannot_run(&format!("{} missing (scripts/setup-python installs torch and the exporter)", python().display()));
        return None;
    }
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    let dir = DIR.get_or_init(|| {
        let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("parity");
        std::fs::create_dir_all(&d).expect("tmp dir");
        d
    });
    let p = dir.join(format!("discorl_{norm}.onnx"));
    if !p.exists() {
        let st = Command::new(python())
            .current_dir(workspace().join("host/python"))
            .args(["-m", "omnidrive.export", "--pickle"])
            .arg(discorl.join("distillation_model.pkl"))
            .arg("-o")
            .arg(&p)
            .args(["--input-norm", norm])
            .status()
            .expect("run the venv python (scripts/setup-python)");
        assert!(st.success(), "python -m omnidrive.export failed for {norm}");
    }
    Some(p)
}

#[test]
fn tiny_student_runtime_matches_f64_reference() {
    let c = compile_onnx(&common::tiny_model_bytes(), "tiny", &CompileOptions::default()).expect("compiles");
    let frames = noise_frames(20, 12, 6, 3);
    let rt = run_runtime(&c.blob, &frames).expect("runtime runs");
    let reference = run_reference(&c, &frames).expect("reference runs");
    let a = compare(&rt, &reference, REL, 1e-5);
    println!("tiny: runtime vs f64 reference: {a}");
    assert!(a.within_tolerance && a.argmax_agreement == 1.0, "{a}");
    // The logits are not trivially equal across frames (the test would be blind otherwise).
    assert!(rt.windows(2).any(|w| (w[0][0] - w[1][0]).abs() > 1e-3), "{rt:?}");
    // tract on the same ONNX: runs without ../shared/discorl too.
    #[cfg(feature = "tract")]
    {
        let p = std::env::temp_dir().join(format!("omnidrive-parity-tiny-{}.onnx", std::process::id()));
        std::fs::write(&p, common::tiny_model_bytes()).expect("write tiny.onnx");
        let t = omnidrive_onnx::verify::run_tract(&p, &c, &frames);
        let _ = std::fs::remove_file(&p);
        // The file ends in Softmax (the compiler drops it): tract returns probabilities.
        let want = omnidrive_onnx::verify::in_onnx_output_space(&c, reference.clone());
        let a = compare(&t.expect("tract runs"), &want, REL, 1e-5);
        println!("tiny: tract vs f64 reference (softmax, the file's output): {a}");
        assert!(a.within_tolerance && a.argmax_agreement == 1.0, "{a}");
    }
}

fn discorl_case(norm: &str, key: &str) {
    let Some(d) = discorl() else { return };
    let Some(onnx) = exported(norm, &d) else { return };
    let c = omnidrive_onnx::compile_file(&onnx, &CompileOptions::default()).expect("compiles");
    println!("{}", c.report);
    // 112²·64·147 + 56²·64·576 + 14²·64·576 + 2304·4 (README: about 240.9 M)
    assert_eq!(c.report.macs, 240_854_016);
    let npz = d.join("reference_io.npz");
    let frames = frames::read_npz_frames(&npz, "frames_hwc_rgb_u8").expect("frames");
    let want = widen(&frames::read_npz_logits(&npz, key).expect("logits"));
    let rt = run_runtime(&c.blob, &frames).expect("runtime runs");
    let a = compare(&rt, &want, REL, ABS);
    println!("DisCoRL {norm}: runtime vs {key}: {a}");
    assert!(a.within_tolerance && a.argmax_agreement == 1.0, "{a}");
    // The naive f64 interpreter is slow on 240 M MACs: two frames (one of each kind) suffice.
    let two = [frames[0].clone(), frames[frames.len() - 1].clone()];
    let r = run_reference(&c, &two).expect("reference runs");
    let b = compare(&r, &[want[0].clone(), want[want.len() - 1].clone()], REL, ABS);
    println!("DisCoRL {norm}: f64 interpreter vs {key}: {b}");
    assert!(b.within_tolerance && b.argmax_agreement == 1.0, "{b}");
    #[cfg(feature = "tract")]
    {
        let t = omnidrive_onnx::verify::run_tract(&onnx, &c, &frames).expect("tract runs");
        let a = compare(&t, &want, REL, ABS);
        println!("DisCoRL {norm}: tract vs {key}: {a}");
        assert!(a.within_tolerance && a.argmax_agreement == 1.0, "{a}");
    }
}

#[test]
fn discorl_student_raw255() {
    discorl_case("raw255", "logits_raw255_transposed");
}

#[test]
fn discorl_student_imagenet() {
    discorl_case("imagenet", "logits_imagenet_transposed");
}

/// `omnidrive verify`'s engine: runtime, tract, onnxruntime and the f64 interpreter agree
/// on the generated student, whose file ends in Softmax (compared in probability space).
#[cfg(feature = "tract")]
#[test]
fn verify_file_agrees_on_every_engine_pair() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = root.join(".venv/bin/python");
    if !python.exists() {
        cannot_run(&format!("{} missing (scripts/setup-python installs onnxruntime)", python.display()));
        return;
    }
    let p = std::env::temp_dir().join(format!("omnidrive-verify-tiny-{}.onnx", std::process::id()));
    std::fs::write(&p, common::tiny_model_bytes()).expect("write tiny.onnx");
    let r = omnidrive_onnx::verify::verify_file(&p, None, None, &python, &CompileOptions::default());
    let _ = std::fs::remove_file(&p);
    let r = r.expect("verify runs");
    println!("{r}");
    assert_eq!(r.frames, 8);
    assert!(r.rows.len() >= 5, "{r}");
    for (e, b, a) in &r.rows {
        assert!(a.within_tolerance && a.argmax_agreement == 1.0, "{e} vs {b}: {a}");
    }
}
