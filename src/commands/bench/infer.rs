//! `semgrid bench infer`.

use super::{spread, time_ms};
use crate::commands::{kitti_points, ProviderArgs};
use anyhow::{Context, Result};
use clap::Args;
use gridcore::{MapperConfig, Mode};
use semgrid::mapper::Mapper;
use std::path::{Path, PathBuf};

/// `semgrid bench infer`.
#[derive(Args)]
pub struct InferBench {
    /// The model (.onnx).
    model: PathBuf,
    #[command(flatten)]
    gpu: ProviderArgs,
    /// Timed repetitions of each (after one warm-up).
    #[arg(long, default_value_t = 20)]
    reps: usize,
    /// A layers file (5, 501, 1001) to feed instead of a simulated scan's.
    #[arg(long)]
    layers: Option<PathBuf>,
}

impl InferBench {
    /// Times the whole call against the bare run; the last line is the figure.
    pub fn run(self) -> Result<()> {
        let values = match &self.layers {
            Some(p) => semgrid::io::read_layers_f32(p)?,
            None => {
                let cfg = semgrid::simulate::SimConfig::default();
                let (bin, _) = semgrid::simulate::generate_scan(&cfg, 0);
                let mut mapper = Mapper::new(Mode::Exact, MapperConfig::default())?;
                mapper.compute(&kitti_points(&bin, Path::new("simulated scan"))?)?;
                mapper.layers().as_slice().to_vec()
            }
        };
        let view = gridcore::GridLayers::new(&values).context("layers")?;
        let mut seg = gridinfer::Segmenter::try_new(&self.model, self.gpu.options()?)?;
        let mut grid = vec![0u8; gridcore::CELLS];
        seg.segment(&view, &mut grid)?;
        // The input of the bare run (contract 1: the normalised channels, as the call above left
        // them; contract 2: a copy of the layers, which the call itself feeds in place).
        seg.prepare(&view)?;
        seg.run_prepared(|_| ())?;
        let (mut full, mut bare) = (Vec::new(), Vec::new());
        for _ in 0..self.reps.max(1) {
            let (r, ms) = time_ms(|| seg.segment(&view, &mut grid));
            r?;
            full.push(ms);
            // The same session on the prepared input, nothing around it.
            let (r, ms) = time_ms(|| seg.run_prepared(|_| ()));
            r?;
            bare.push(ms);
        }
        let (med, min, max) = spread(&mut full);
        let (bare_med, bare_min, _) = spread(&mut bare);
        println!("bare ONNX Runtime run: median_ms={bare_med:.3} min_ms={bare_min:.3}");
        println!(
            "infer provider={} model={} median_ms={med:.3} min_ms={min:.3} max_ms={max:.3} overhead_pct={:.2}",
            seg.provider().name(),
            semgrid::pipeline::model_name(&self.model),
            (med - bare_med) / bare_med * 100.0
        );
        Ok(())
    }
}
