//! `omnidrive`: the operator's command line.
use clap::{Parser, Subcommand};

mod cmd_model;

/// Put a learned DisCoRL policy on a 3-wheel omni robot: compile, drive, test.
#[derive(Parser, Debug)]
#[command(name = "omnidrive", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Compile an ONNX student into a model blob (.odm) for the runtime.
    Compile(cmd_model::CompileArgs),
    /// Show what a model blob contains: ops, shapes, MACs, arena, sizes.
    Inspect(cmd_model::InspectArgs),
    /// Runtime vs tract vs onnxruntime on frames (needs `--features verify`).
    Verify(cmd_model::VerifyArgs),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Compile(a) => cmd_model::compile(&a),
        Command::Inspect(a) => cmd_model::inspect(&a),
        Command::Verify(a) => cmd_model::verify(&a),
    }
}
