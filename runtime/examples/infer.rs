//! Runs a model blob on raw RGB8 frames with a chosen ISA and prints the logits as JSON
//! lines: the architecture-independent half of `scripts/arm-check` (parity of the NEON and
//! portable kernels under qemu-aarch64 against the reference logits, and instructions
//! retired per inference).
//!
//! ```text
//! cargo run --release -p omnidrive-runtime --features std --example infer -- \
//!     BLOB WIDTHxHEIGHT [--isa detect|neon|portable|avx2|avx512] [--repeat N] FRAME.rgb...
//! ```
//!
//! `--repeat N` preprocesses each frame once and runs the network N times on it (the input
//! tensor restored before each run, since a run consumes it), printing the last logits; the
//! difference of two instruction counts with different N is the network's cost per run.
use std::process::ExitCode;

use omnidrive_runtime::{Image, Isa, Model};

fn parse_isa(s: &str) -> Result<Isa, String> {
    Ok(match s {
        "detect" => Isa::detect(),
        "neon" => Isa::Neon,
        "portable" => Isa::Portable,
        "avx2" => Isa::Avx2Fma,
        "avx512" => Isa::Avx512,
        _ => return Err(format!("--isa {s}: expected detect, neon, portable, avx2 or avx512")),
    })
}

fn run() -> Result<(), String> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut take = |flag: &str| -> Option<String> {
        let i = args.iter().position(|a| a == flag)?;
        let v = args.get(i + 1).cloned();
        args.drain(i..(i + 2).min(args.len()));
        v
    };
    let isa = parse_isa(&take("--isa").unwrap_or_else(|| "detect".into()))?;
    let repeat: usize = take("--repeat").map_or(Ok(1), |v| v.parse().map_err(|e| format!("--repeat {v}: {e}")))?;
    let [blob, size, frames @ ..] = args.as_slice() else {
        return Err("usage: infer BLOB WIDTHxHEIGHT [--isa …] [--repeat N] FRAME.rgb...".into());
    };
    let (w, h) = size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<usize>().ok()?, h.parse::<usize>().ok()?)))
        .ok_or_else(|| format!("{size}: expected WIDTHxHEIGHT"))?;
    if !isa.available() {
        return Err(format!("{isa:?} kernels are not available on this CPU"));
    }
    let bytes = std::fs::read(blob).map_err(|e| format!("{blob}: {e}"))?;
    let model = Model::load(&bytes).map_err(|e| format!("{blob}: {e}"))?;
    let mut arena = vec![0.0f32; model.required_arena_len()];
    for path in frames {
        let pixels = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
        if pixels.len() != w * h * 3 {
            return Err(format!("{path}: {} bytes, a {w}x{h} RGB8 frame has {}", pixels.len(), w * h * 3));
        }
        model.preprocess(&Image::rgb8(&pixels, w, h), &mut arena).map_err(|e| format!("{path}: {e}"))?;
        let input = model.input_mut(&mut arena).map_err(|e| format!("{path}: {e}"))?.to_vec();
        let mut logits = Vec::new();
        for _ in 0..repeat {
            model.input_mut(&mut arena).map_err(|e| format!("{path}: {e}"))?.copy_from_slice(&input);
            logits = model.run_with_isa(isa, &mut arena).map_err(|e| format!("{path}: {e}"))?.logits().to_vec();
        }
        let list: Vec<String> = logits.iter().map(|v| format!("{v:?}")).collect();
        println!("{{\"frame\": \"{path}\", \"isa\": \"{isa:?}\", \"logits\": [{}]}}", list.join(", "));
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("infer: {e}");
            ExitCode::FAILURE
        }
    }
}
