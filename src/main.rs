//! The `semgrid` command-line tool: the [`Cli`] and its dispatch; each subcommand is a module of
//! `commands` that calls the `semgrid` library.

mod commands;

use clap::{Parser, Subcommand};
use commands::*;

/// Semantic grid maps from sparse LiDAR.
///
/// Turns single LiDAR scans (KITTI / SemanticKITTI `.bin`: float32 x, y, z, remission) into
/// five-layer bird's-eye grid maps: 501 rows x 1001 columns of 0.1 m cells around the sensor
/// (x forward in [-50.05, 50.05) m, y left in (-25.05, 25.05] m). Layers, in order: mean
/// intensity, min detected height, max detected height, observability (rays passing through
/// the cell) and min observed height. Empty cells are NaN (observability: 0).
#[derive(Parser)]
#[command(version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    Demo(demo::DemoArgs),
    Simulate(simulate::SimulateArgs),
    Layers(layers::LayersArgs),
    Dataset(dataset::DatasetArgs),
    Encode(encode::EncodeArgs),
    Eval(eval::EvalArgs),
    #[cfg(feature = "infer")]
    Predict(predict::PredictArgs),
    #[cfg(feature = "infer")]
    Run(run::RunArgs),
    /// Benchmarks that print measured figures.
    Bench {
        #[command(subcommand)]
        what: bench::BenchCmd,
    },
}

fn main() {
    restore_sigpipe();
    #[cfg(feature = "infer")]
    gridinfer::log_warnings_to_stderr();
    let result = match Cli::parse().cmd {
        Cmd::Demo(c) => c.run(),
        Cmd::Simulate(c) => c.run(),
        Cmd::Layers(c) => c.run(),
        Cmd::Dataset(c) => c.run(),
        Cmd::Encode(c) => c.run(),
        Cmd::Eval(c) => c.run(),
        #[cfg(feature = "infer")]
        Cmd::Predict(c) => c.run(),
        #[cfg(feature = "infer")]
        Cmd::Run(c) => c.run(),
        Cmd::Bench { what } => what.run(),
    };
    if let Err(e) = result {
        // `{:#}`: the error with its whole chain of causes.
        eprintln!("semgrid: error: {e:#}");
        std::process::exit(1);
    }
}

/// Rust ignores SIGPIPE, so `semgrid ... | head` would panic on the closed pipe; a command-line
/// tool should end quietly there instead, as C tools do.
#[cfg(unix)]
fn restore_sigpipe() {
    // SAFETY: resetting a signal's disposition to its default before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn restore_sigpipe() {}
