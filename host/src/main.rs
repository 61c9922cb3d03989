//! `omnidrive`: the operator's command line.
use clap::{Parser, Subcommand};

/// Put a learned DisCoRL policy on a 3-wheel omni robot: compile, drive, test.
#[derive(Parser, Debug)]
#[command(name = "omnidrive", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {}
}
