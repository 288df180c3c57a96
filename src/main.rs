//! The `depthc` command line. One file per subcommand under `src/cli/`.

mod cli;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "depthc",
    version,
    about = "LiDAR depth completion on the GPU (WGSL through wgpu/Vulkan)"
)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List Vulkan adapters with their limits and features.
    Devices(cli::devices::DevicesArgs),
    /// Describe a model file: inputs, outputs, ops, parameters, FLOPs, provenance.
    Info(cli::info::InfoArgs),
    /// Run a model on input files and write every output to a safetensors file.
    Run(cli::run::RunArgs),
    /// Time a model (whole and per node) at a given input size.
    Bench(cli::bench::BenchArgs),
    /// KITTI depth-completion metrics (MAE, RMSE, iMAE, iRMSE, REL, δ) of predictions vs ground truth.
    Eval(cli::eval::EvalArgs),
    /// Project a raw Velodyne scan into camera 2 as a sparse KITTI depth PNG.
    Project(cli::project::ProjectArgs),
    /// A LiDAR scan → its spherical range image (EXR + preview), or a range image → a PLY point cloud.
    RangeImage(cli::range_image::RangeImageArgs),
    /// Generate seeded synthetic frames (sparse LiDAR, dense ground truth, image) with exact ground truth.
    Synth(cli::synth::SynthArgs),
    /// Complete a whole dataset: every sparse depth file into an output folder (resumable, shardable).
    Complete(cli::complete::CompleteArgs),
    /// The high-frequency map of a depth map (wavelet decomposition, LL zeroed, reconstructed) as an EXR.
    Hf(cli::hf::HfArgs),
}

/// Exits quietly, as a Unix filter does, when stdout is a pipe whose reader has gone
/// (`depthc info MODEL | head`): `println!` panics on EPIPE (Rust ignores SIGPIPE), and the
/// panic's message and backtrace would only be noise. Status 141 is what a shell reports for a
/// process that SIGPIPE ended.
fn exit_quietly_on_broken_pipe() {
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let msg = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.starts_with("failed printing to stdout") && msg.contains("Broken pipe") {
            std::process::exit(141);
        }
        default_hook(info);
    }));
}

fn main() -> ExitCode {
    exit_quietly_on_broken_pipe();
    let args = Args::parse();
    let result = match args.command {
        Command::Devices(a) => cli::devices::main(a),
        Command::Info(a) => cli::info::main(a),
        Command::Run(a) => cli::run::main(a),
        Command::Bench(a) => cli::bench::main(a),
        Command::Eval(a) => cli::eval::main(a),
        Command::Project(a) => cli::project::main(a),
        Command::RangeImage(a) => cli::range_image::main(a),
        Command::Synth(a) => cli::synth::main(a),
        Command::Complete(a) => cli::complete::main(a),
        Command::Hf(a) => cli::hf::main(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
