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
    /// The model (.onnx).
    model: PathBuf,
    #[command(flatten)]
    map: MapArgs,
    #[command(flatten)]
    gpu: ProviderArgs,
    /// Timed repetitions (after one warm-up).
    #[arg(long, default_value_t = 10)]
    reps: usize,
}

impl PipelineBench {
    /// Times every stage; the last line is the figure.
    pub fn run(self) -> Result<()> {
        let bytes = semgrid::io::read_scan_bytes(&self.scan)?;
        let points = kitti_points(&bytes, &self.scan)?;
        let mut mapper = Mapper::new(self.map.mode(), self.map.config())?;
        let mut seg = gridinfer::Segmenter::try_new(&self.model, self.gpu.options()?)?;
        let mut grid = vec![0u8; gridcore::CELLS];
        // Contract 2: the normalisation and the argmax are inside the model's run, which is
        // timed as the segmenter runs it (the layers fed in place, the class ids copied out).
        let v2 = seg.contract().version == 2;
        // Contract 1: the argmax is timed on a copy of the logits (taken once), the run without
        // that copy.
        mapper.compute(&points)?;
        let mut logits = Vec::new();
        if !v2 {
            logits.resize(gridcore::CLASSES * gridcore::CELLS, 0.0);
            seg.logits(&mapper.layers(), &mut logits)?;
        }
        let mut stages: [Vec<f64>; 4] = Default::default();
        for rep in 0..=self.reps.max(1) {
            let (r, layers_ms) = time_ms(|| mapper.compute(&points));
            r?;
            let (norm_ms, run_ms, argmax_ms) = if v2 {
                let (r, run_ms) = time_ms(|| seg.segment(&mapper.layers(), &mut grid));
                r?;
                (0.0, run_ms, 0.0)
            } else {
                let (r, norm_ms) = time_ms(|| seg.prepare(&mapper.layers()));
                r?;
                let (r, run_ms) = time_ms(|| seg.run_prepared(|_| ()));
                r?;
                let (_, argmax_ms) = time_ms(|| gridinfer::argmax(&logits, &mut grid));
                (norm_ms, run_ms, argmax_ms)
            };
            if rep > 0 {
                for (s, v) in stages
                    .iter_mut()
                    .zip([layers_ms, norm_ms, run_ms, argmax_ms])
                {
                    s.push(v);
                }
            }
        }
        let med: Vec<f64> = stages.iter_mut().map(|s| spread(s).0).collect();
        if v2 {
            println!("contract 2: normalisation and argmax run inside the model (run_ms)");
        }
        println!(
            "pipeline model={} provider={} points={} layers_ms={:.3} normalise_ms={:.3} run_ms={:.3} argmax_ms={:.3} total_ms={:.3}",
            semgrid::pipeline::model_name(&self.model),
            seg.provider().name(),
            points.len(),
            med[0],
            med[1],
            med[2],
            med[3],
            med.iter().sum::<f64>()
        );
        Ok(())
    }
}
