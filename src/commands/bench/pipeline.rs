//! `semgrid bench pipeline`.

use super::{spread, time_ms};
use crate::commands::{kitti_points, MapArgs, ProviderArgs};
use anyhow::Result;
use clap::Args;
use semgrid::mapper::Mapper;
use std::path::PathBuf;

/// `semgrid bench pipeline`.
#[derive(Args)]
pub struct PipelineBench {
    /// The scan (.bin).
    scan: PathBuf,
    /// The model (.onnx); several are timed in turn within every repetition (same run,
    /// interleaved), one line each, in the order given.
    #[arg(required = true)]
    models: Vec<PathBuf>,
    #[command(flatten)]
    map: MapArgs,
    #[command(flatten)]
    gpu: ProviderArgs,
    /// Timed repetitions (after one warm-up).
    #[arg(long, default_value_t = 10)]
    reps: usize,
}

/// One model under test and its stage times (layers, normalise, run, argmax).
struct Timed {
    seg: gridinfer::Segmenter,
    /// Contract 1: a copy of the logits (taken once), on which the argmax is timed.
    logits: Vec<f32>,
    stages: [Vec<f64>; 4],
}

impl PipelineBench {
    /// Times every stage; the last line is the figure (of the last model).
    pub fn run(self) -> Result<()> {
        let bytes = semgrid::io::read_scan_bytes(&self.scan)?;
        let points = kitti_points(&bytes, &self.scan)?;
        let mut mapper = Mapper::new(self.map.mode(), self.map.config())?;
        let mut grid = vec![0u8; gridcore::CELLS];
        mapper.compute(&points)?;
        let mut timed = Vec::with_capacity(self.models.len());
        for model in &self.models {
            let mut seg = gridinfer::Segmenter::try_new(model, self.gpu.options()?)?;
            let mut logits = Vec::new();
            // Contract 2: the normalisation and the argmax are inside the model's run, which
            // is timed as the segmenter runs it (the layers fed in place, the class ids copied
            // out). Contract 1: the run is timed without the logits' copy, the argmax on it.
            if seg.contract().version != 2 {
                logits.resize(gridcore::CLASSES * gridcore::CELLS, 0.0);
                seg.logits(&mapper.layers(), &mut logits)?;
            }
            timed.push(Timed {
                seg,
                logits,
                stages: Default::default(),
            });
        }
        for rep in 0..=self.reps.max(1) {
            for t in &mut timed {
                let (r, layers_ms) = time_ms(|| mapper.compute(&points));
                r?;
                let (norm_ms, run_ms, argmax_ms) = if t.logits.is_empty() {
                    let (r, run_ms) = time_ms(|| t.seg.segment(&mapper.layers(), &mut grid));
                    r?;
                    (0.0, run_ms, 0.0)
                } else {
                    let (r, norm_ms) = time_ms(|| t.seg.prepare(&mapper.layers()));
                    r?;
                    let (r, run_ms) = time_ms(|| t.seg.run_prepared(|_| ()));
                    r?;
                    let (_, argmax_ms) = time_ms(|| gridinfer::argmax(&t.logits, &mut grid));
                    (norm_ms, run_ms, argmax_ms)
                };
                if rep > 0 {
                    for (s, v) in t
                        .stages
                        .iter_mut()
                        .zip([layers_ms, norm_ms, run_ms, argmax_ms])
                    {
                        s.push(v);
                    }
                }
            }
        }
        for (t, model) in timed.iter_mut().zip(&self.models) {
            let med: Vec<f64> = t.stages.iter_mut().map(|s| spread(s).0).collect();
            if t.logits.is_empty() {
                println!("contract 2: normalisation and argmax run inside the model (run_ms)");
            }
            println!(
                "pipeline model={} provider={} points={} layers_ms={:.3} normalise_ms={:.3} run_ms={:.3} argmax_ms={:.3} total_ms={:.3}",
                semgrid::pipeline::model_name(model),
                t.seg.provider().name(),
                points.len(),
                med[0],
                med[1],
                med[2],
                med[3],
                med.iter().sum::<f64>()
            );
        }
        Ok(())
    }
}
