//! Owned mappers for std users: gridcore's [`GridMapper`] with heap storage, and the polar
//! lookup table built once and shared between threads.

use anyhow::{anyhow, Result};
use gridcore::{
    GridLayers, GridMapper, MapperConfig, Mode, PolarConfig, PolarGrid, PolarLut, ScanStats,
    StridedPoints, LAYERS_LEN, SCRATCH_LEN,
};
use std::sync::Arc;

/// A polar lookup table on the heap, shareable between mappers (and threads).
pub type SharedLut = Arc<PolarLut<Box<[u32]>>>;

/// Builds the polar lookup table for `config` (about 0.5 s in a release build).
pub fn build_lut(config: PolarConfig) -> Result<SharedLut> {
    let lut = PolarLut::new_boxed(config).map_err(|e| anyhow!("polar table: {e}"))?;
    Ok(Arc::new(lut))
}

/// A grid mapper that owns its storage; reuse it scan after scan.
pub struct Mapper {
    inner: GridMapper<Box<[f32]>, Box<[u32]>>,
    polar: Option<(SharedLut, PolarGrid<Box<[f32]>>)>,
    mode: Mode,
    /// Dense planes of the parts beyond the first of [`Mapper::compute_parallel`], made on
    /// its first call with that many parts.
    extra: Vec<f32>,
}

/// Runs gridcore's tasks on rayon's current pool (the global one, or the one installed).
#[derive(Clone, Copy, Debug, Default)]
pub struct Rayon;

impl gridcore::Parallel for Rayon {
    fn run_tasks<T: gridcore::Task>(&self, tasks: &mut [T]) {
        use rayon::prelude::*;
        tasks.par_iter_mut().for_each(|t| t.run());
    }
}

impl Mapper {
    /// A mapper for `mode`; builds a polar lookup table when `mode` is polar.
    pub fn new(mode: Mode, config: MapperConfig) -> Result<Self> {
        let lut = match mode {
            Mode::Polar => Some(build_lut(PolarConfig::default())?),
            Mode::Exact => None,
        };
        Self::with_lut(mode, config, lut)
    }

    /// A mapper for `mode` that uses the given shared table in polar mode.
    pub fn with_lut(mode: Mode, config: MapperConfig, lut: Option<SharedLut>) -> Result<Self> {
        let inner = GridMapper::new_boxed(config).map_err(|e| anyhow!("mapper: {e}"))?;
        let polar = match (mode, lut) {
            (Mode::Polar, Some(lut)) => {
                let grid =
                    PolarGrid::new_boxed(lut.config()).map_err(|e| anyhow!("polar grid: {e}"))?;
                Some((lut, grid))
            }
            (Mode::Polar, None) => return Err(anyhow!("polar mode needs a lookup table")),
            (Mode::Exact, _) => None,
        };
        Ok(Self {
            inner,
            polar,
            mode,
            extra: Vec::new(),
        })
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Computes the layers of one scan. An error (which this type's own storage and table
    /// never cause) leaves no stale layers behind being taken for this scan's: it is returned.
    pub fn compute(&mut self, points: &StridedPoints<'_>) -> Result<ScanStats> {
        let stats = match &mut self.polar {
            Some((lut, grid)) => self.inner.compute_polar(points, lut, grid),
            None => self.inner.compute_exact(points),
        };
        stats.map_err(|e| anyhow!("{} mapper: {e}", self.mode.name()))
    }

    /// Computes the layers of one scan split into `parts` parts (1 to 16) run on rayon's pool:
    /// the same bits as [`Mapper::compute`]. In exact mode each part beyond the first takes 6 MB
    /// of extra storage, made on the first call; polar mode takes none.
    pub fn compute_parallel(
        &mut self,
        points: &StridedPoints<'_>,
        parts: usize,
    ) -> Result<ScanStats> {
        let polar_config = self
            .polar
            .as_ref()
            .map_or(PolarConfig::default(), |(lut, _)| lut.config());
        let need = gridcore::parallel_extra_len(self.mode, parts, polar_config)
            .map_err(|e| anyhow!("{parts} parts: {e}"))?;
        if self.extra.len() < need {
            self.extra.resize(need, 0.0);
        }
        let stats = match &mut self.polar {
            Some((lut, grid)) => {
                self.inner
                    .compute_polar_parallel(points, lut, grid, &mut self.extra, parts, &Rayon)
            }
            None => self
                .inner
                .compute_exact_parallel(points, &mut self.extra, parts, &Rayon),
        };
        stats.map_err(|e| anyhow!("{} mapper: {e}", self.mode.name()))
    }

    /// The layers of the last scan.
    pub fn layers(&self) -> GridLayers<'_> {
        self.inner.layers()
    }

    /// Number of entries of the polar lookup table, in polar mode.
    pub fn lut_entries(&self) -> Option<usize> {
        self.polar.as_ref().map(|(lut, _)| lut.entries())
    }

    /// Bytes of storage this mapper holds, by part: layers, scratch, and in polar mode the
    /// polar grid and the (shareable) lookup table.
    pub fn footprint(&self) -> Footprint {
        let (polar_grid, lut) = match &self.polar {
            Some((lut, _)) => (
                PolarGrid::<Box<[f32]>>::required_len(lut.config()).unwrap_or(0) * 4,
                lut.storage_len() * 4,
            ),
            None => (0, 0),
        };
        Footprint {
            layers: LAYERS_LEN * 4,
            scratch: SCRATCH_LEN * 4,
            polar_grid,
            lut,
        }
    }
}

/// Storage of a mapper in bytes, by part.
#[derive(Clone, Copy, Debug)]
pub struct Footprint {
    /// The five layers (`LAYERS_LEN` f32).
    pub layers: usize,
    /// Point counts and touched-cell list (`SCRATCH_LEN` u32).
    pub scratch: usize,
    /// Polar accumulation planes (polar mode).
    pub polar_grid: usize,
    /// Polar lookup table (polar mode; one table can serve many mappers).
    pub lut: usize,
}

impl Footprint {
    /// All parts together.
    pub fn total(&self) -> usize {
        self.layers + self.scratch + self.polar_grid + self.lut
    }
}
