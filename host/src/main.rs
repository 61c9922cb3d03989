//! `omnidrive`: the operator's command line.
use clap::{Parser, Subcommand};

mod cmd_demo;
mod cmd_hil;
mod cmd_model;
mod cmd_pipeline;
mod cmd_sim;
mod cmd_sim_robot;
mod cmd_soak;

mod bus;
mod machine;
mod randomize_args;
mod cmd_flash;
mod cmd_monitor;
mod cmd_record;
mod cmd_replay;
mod cmd_teleop;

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
    /// Run the bundled student on the built-in simulator through the firmware control loop.
    Demo(cmd_demo::DemoArgs),
    /// HIL scenario runner: fault scenarios (stop latency, virtual ms) and task episodes.
    Hil(cmd_hil::HilArgs),
    /// Real-time soak benchmark: deadline misses, frame -> CAN latency, RSS drift.
    Soak(cmd_soak::SoakArgs),
    /// Decode CAN traffic (live bus or candump -L log) with the project's DBC names.
    Monitor(cmd_monitor::MonitorArgs),
    /// Feed a lockstep recording back into the firmware; check its CAN output bit for bit.
    Replay(cmd_replay::ReplayArgs),
    /// Record a CAN bus (candump -L log) and optionally the camera frames.
    Record(cmd_record::RecordArgs),
    /// Install firmware + model + config on a robot root dir or over ssh, atomically, verified.
    Flash(cmd_flash::FlashArgs),
    /// Operator commands over CAN: arm, mode, teleop actions/velocity, e-stop.
    #[command(visible_alias = "drive")]
    Teleop(cmd_teleop::TeleopArgs),
    /// OmniRobot simulator: episodes with a teacher, datasets, merges, sample frames.
    Sim(cmd_sim::SimArgs),
    /// Evaluate a compiled student (in the runtime) or a teacher on N seeded episodes of a task.
    Eval(cmd_pipeline::EvalArgs),
    /// DisCoRL pipeline: per-task datasets, continual distillation, compile, forgetting matrix.
    Pipeline(cmd_pipeline::PipelineArgs),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        // Logs usually go to a file or journald on the robot: colour codes only on a terminal.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Eval(a) => cmd_pipeline::eval(&a),
        Command::Pipeline(a) => cmd_pipeline::pipeline(&a),
        Command::Compile(a) => cmd_model::compile(&a),
        Command::Inspect(a) => cmd_model::inspect(&a),
        Command::Verify(a) => cmd_model::verify(&a),
        Command::Demo(a) => cmd_demo::demo(&a),
        Command::Hil(a) => cmd_hil::hil(&a),
        Command::Soak(a) => cmd_soak::soak(&a),
        Command::Monitor(a) => cmd_monitor::monitor(&a),
        Command::Replay(a) => cmd_replay::run(&a),
        Command::Record(a) => cmd_record::record(&a),
        Command::Flash(a) => cmd_flash::flash(&a),
        Command::Teleop(a) => cmd_teleop::teleop(&a),
        Command::Sim(a) => cmd_sim::run(&a),
    }
}
