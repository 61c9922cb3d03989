//! `omnidrive compile | inspect | verify`: ONNX student → model blob, what a blob holds, and
//! parity of the runtime against tract and onnxruntime.
//!
//! ```text
//! omnidrive compile student.onnx -o student.odm [--emit rust]
//! omnidrive inspect student.odm
//! omnidrive verify student.onnx --frames ../shared/discorl/reference_io.npz    # --features verify
//! ```

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use omnidrive_onnx::metadata::{MetaOverrides, parse_normalisation};
use omnidrive_onnx::{CompileOptions, compile_file, rust_source};

/// Output forms of `omnidrive compile`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Emit {
    /// The `.odm` blob only.
    Blob,
    /// The blob plus a `.rs` file that links it into firmware with `include_bytes!`.
    Rust,
}

/// `omnidrive compile`.
#[derive(Args, Debug)]
pub struct CompileArgs {
    /// ONNX file written by `python -m omnidrive.export`.
    pub onnx: PathBuf,
    /// Blob to write (default: the ONNX path with `.odm`).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Also write Rust source (`<output>.rs`) that embeds the blob.
    #[arg(long, value_enum, default_value_t = Emit::Blob)]
    pub emit: Emit,
    /// Override the input normalisation recorded in the ONNX metadata (raw255, unit, imagenet, perframe).
    #[arg(long)]
    pub input_norm: Option<String>,
    /// Override the action names (comma-separated).
    #[arg(long)]
    pub actions: Option<String>,
    /// Treat a plain NCHW input as robotics-rl-srl's transposed NCWH.
    #[arg(long)]
    pub rlsrl_layout: bool,
    /// Cut the largest centred square from camera frames before resizing.
    #[arg(long)]
    pub centre_crop: bool,
}

/// `omnidrive inspect`.
#[derive(Args, Debug)]
pub struct InspectArgs {
    /// Model blob (`.odm`).
    pub blob: PathBuf,
}

/// `omnidrive verify`.
#[derive(Args, Debug)]
pub struct VerifyArgs {
    /// ONNX file.
    pub onnx: PathBuf,
    /// npz with `frames_hwc_rgb_u8` (N, H, W, 3); default: 8 generated noise frames.
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// Also compare against this npz logit array in `--frames` (e.g. logits_raw255_transposed).
    #[arg(long)]
    pub reference_key: Option<String>,
    /// Python with onnxruntime and omnidrive installed (default: .venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Override the input normalisation recorded in the ONNX metadata.
    #[arg(long)]
    pub input_norm: Option<String>,
}

fn options(input_norm: &Option<String>, actions: &Option<String>, rlsrl: bool, crop: bool) -> Result<CompileOptions> {
    let mut ov = MetaOverrides::default();
    if let Some(n) = input_norm {
        ov.normalisation = Some(parse_normalisation(n).with_context(|| format!("--input-norm {n}: use raw255, unit, imagenet or perframe"))?);
    }
    if let Some(a) = actions {
        ov.actions = Some(a.split(',').map(|s| s.trim().to_string()).collect());
    }
    if rlsrl {
        ov.rlsrl_layout = Some(true);
    }
    if crop {
        ov.crop = Some(omnidrive_runtime::format::Crop::CentreSquare);
    }
    Ok(CompileOptions { overrides: ov, ..Default::default() })
}

/// Compiles an ONNX file to a blob (and optionally Rust source).
pub fn compile(a: &CompileArgs) -> Result<()> {
    let opts = options(&a.input_norm, &a.actions, a.rlsrl_layout, a.centre_crop)?;
    let c = compile_file(&a.onnx, &opts)?;
    let out = a.output.clone().unwrap_or_else(|| a.onnx.with_extension("odm"));
    std::fs::write(&out, &c.blob).with_context(|| format!("writing {}", out.display()))?;
    println!("{}", c.report);
    println!("wrote {} ({} bytes)", out.display(), c.blob.len());
    if a.emit == Emit::Rust {
        let rs = out.with_extension("rs");
        let file_name = out.file_name().and_then(|s| s.to_str()).context("output name is not UTF-8")?;
        let src_name = a.onnx.file_name().and_then(|s| s.to_str()).unwrap_or("model.onnx");
        std::fs::write(&rs, rust_source(file_name, &c, src_name)).with_context(|| format!("writing {}", rs.display()))?;
        println!("wrote {}", rs.display());
    }
    Ok(())
}

/// Reads a blob into 64-byte-aligned memory (the weights are borrowed as `f32`).
pub fn read_blob(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading {}", path.display()))
}

/// Prints what a blob contains, as loaded by the runtime.
pub fn inspect(a: &InspectArgs) -> Result<()> {
    let bytes = read_blob(&a.blob)?;
    let model = omnidrive_runtime::Model::load(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", a.blob.display()))?;
    print!("{}", omnidrive_onnx::inspect::describe(&model, bytes.len()));
    Ok(())
}

/// Runtime vs tract vs onnxruntime (and an optional stored reference) on frames.
pub fn verify(a: &VerifyArgs) -> Result<()> {
    #[cfg(feature = "verify")]
    {
        let opts = options(&a.input_norm, &None, false, false)?;
        let python = a.python.clone().unwrap_or_else(|| PathBuf::from(".venv/bin/python"));
        let report = omnidrive_onnx::verify::verify_file(&a.onnx, a.frames.as_deref(), a.reference_key.as_deref(), &python, &opts)?;
        print!("{report}");
        if !report.all_ok() {
            bail!("parity check failed");
        }
        Ok(())
    }
    #[cfg(not(feature = "verify"))]
    {
        let _ = a;
        bail!("this omnidrive was built without tract; rebuild with `cargo run -p omnidrive-host --features verify -- verify ...`")
    }
}
