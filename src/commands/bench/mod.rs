//! `semgrid bench`: benchmarks that print measured figures, each as its last line.

mod accuracy;
mod dataset;
mod dense;
mod floor;
#[cfg(feature = "infer")]
mod infer;
mod layers;
#[cfg(feature = "infer")]
mod pipeline;

use anyhow::Result;
use clap::Subcommand;
use std::time::Instant;

/// Benchmarks that print measured figures.
#[derive(Subcommand)]
pub enum BenchCmd {
    /// Time the layer computation of one scan: warm mapper, file already read; one thread, or
    /// the scan split into --threads parts on as many threads (the same layers, bit for bit).
    /// Several scans are computed in turn, as a sequence comes in, each timed on its own: a
    /// mapper empties the cells that the previous scan touched and the new one does not, which
    /// one scan computed again and again never needs.
    ///
    /// Prints as its last line: layers mode=<mode> points=<n> median_ms=<x> min_ms=<y> max_ms=<z>
    /// (with several scans: n is their mean number of points, the times those of single scans;
    /// with --speedup, the --threads times, after a line of each pair's speedup)
    Layers(layers::LayersBench),
    /// The floor under a layer computation: read every point of the scan once and write the
    /// five planes once, nothing else, single thread (what no mapper can beat).
    ///
    /// Prints as its last line: floor points=<n> median_ms=<x> min_ms=<y> max_ms=<z>
    Floor(floor::FloorBench),
    /// Time the dense ground truth of one frame: single thread, the aggregated scans already in
    /// memory. Simulates a sequence long enough for the frame to aggregate --scans scans.
    ///
    /// Prints as its last line: dense scans=<n> points=<total> median_ms=<x> min_ms=<y> max_ms=<z>
    Dense(dense::DenseBench),
    /// Time dataset generation (layers, sparse and dense ground truth) of a simulated sequence
    /// with 1 and with 2 worker threads; prints scans per second for each.
    Dataset(dataset::DatasetBench),
    /// Measure the polar mode's error against exact mode on scans (the tolerances of docs/accuracy.md).
    ///
    /// Prints per scan: observability relative L1 error, observed-mask agreement, and the p50 /
    /// p99 absolute error of min observed height with the share within 2 cm.
    Accuracy(accuracy::AccuracyBench),
    /// Time a model on one grid: the whole Segmenter call (normalise + run + argmax) against a
    /// bare ONNX Runtime run of the same session on the same prepared input, interleaved, in
    /// this process. The grid is a simulated scan's layers unless --layers gives a file.
    ///
    /// Prints as its last line: infer provider=<p> model=<name> median_ms=<x> min_ms=<y>
    /// max_ms=<z> overhead_pct=<o> (the medians' difference over the bare run's median).
    #[cfg(feature = "infer")]
    Infer(infer::InferBench),
    /// Time scan -> layers -> semantic grid on one scan, by stage (medians), so that a user sees
    /// where the time goes: layers (the mapper, one thread), normalise, run (ONNX Runtime),
    /// argmax (a contract-v2 model does the normalisation and the argmax inside its run). Several
    /// models are timed side by side, in turn within every repetition.
    ///
    /// Prints one line per model, in the order given, the last model's last: pipeline
    /// model=<name> provider=<p> points=<n> layers_ms=<a> normalise_ms=<b> run_ms=<c>
    /// argmax_ms=<d> total_ms=<sum>
    #[cfg(feature = "infer")]
    Pipeline(pipeline::PipelineBench),
}

impl BenchCmd {
    /// Runs the benchmark.
    pub fn run(self) -> Result<()> {
        match self {
            BenchCmd::Layers(b) => b.run(),
            BenchCmd::Floor(b) => b.run(),
            BenchCmd::Dense(b) => b.run(),
            BenchCmd::Dataset(b) => b.run(),
            BenchCmd::Accuracy(b) => b.run(),
            #[cfg(feature = "infer")]
            BenchCmd::Infer(b) => b.run(),
            #[cfg(feature = "infer")]
            BenchCmd::Pipeline(b) => b.run(),
        }
    }
}

/// Median, min and max of timings in ms (sorts them).
fn spread(ms: &mut [f64]) -> (f64, f64, f64) {
    ms.sort_by(f64::total_cmp);
    (ms[ms.len() / 2], ms[0], ms[ms.len() - 1])
}

/// Milliseconds `f` takes.
fn time_ms<R>(f: impl FnOnce() -> R) -> (R, f64) {
    let t = Instant::now();
    let r = f();
    (r, t.elapsed().as_secs_f64() * 1e3)
}
