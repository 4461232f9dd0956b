//! gridcore's [`OwnedMapper`] for the command line: its errors as `anyhow` errors that name
//! the mode, and the parts of a scan run on rayon.

use anyhow::{Context, Result};
use gridcore::{
    GridLayers, MapperConfig, Mode, OwnedMapper, PolarConfig, ScanStats, StridedPoints,
};

pub use gridcore::{Footprint, SharedLut};

/// Builds the polar lookup table for `config` (about 0.5 s in a release build).
pub fn build_lut(config: PolarConfig) -> Result<SharedLut> {
    gridcore::shared_lut(config).context("polar table")
}

/// Runs gridcore's tasks on the calling thread and on rayon's current pool (the one whose
/// worker calls, or the global one).
#[derive(Clone, Copy, Debug, Default)]
pub struct Rayon;

impl gridcore::Parallel for Rayon {
    /// The tasks in their order, each to the next thread that gets free: the calling thread
    /// takes them from one queue at once, beside one rayon job per other thread of the pool (a
    /// caller outside the pool counts as one more thread), so no thread hands the phase to
    /// another and waits for it to start. A thread whose tasks went faster takes the next, and
    /// the last tasks of a phase, which gridcore makes the smallest, are the last to start.
    /// (rayon's own `par_iter_mut` gives each thread a run of consecutive tasks, and a thread
    /// whose run went faster waited for the other's.)
    fn run_tasks<T: gridcore::Task>(&self, tasks: &mut [T]) {
        let caller = usize::from(rayon::current_thread_index().is_none());
        let helpers = (rayon::current_num_threads() + caller)
            .min(tasks.len())
            .saturating_sub(1);
        let queue = std::sync::Mutex::new(tasks.iter_mut());
        let work = || loop {
            // A task's panic is rayon's to pass on; the queue stays usable for the others.
            let next = queue.lock().unwrap_or_else(|e| e.into_inner()).next();
            match next {
                Some(t) => run_task(t),
                None => break,
            }
        };
        rayon::in_place_scope(|s| {
            for _ in 0..helpers {
                s.spawn(|_| work());
            }
            work();
        });
    }
}

/// A grid mapper that owns its storage; reuse it scan after scan.
pub struct Mapper {
    inner: OwnedMapper,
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
        if mode == Mode::Polar && lut.is_none() {
            anyhow::bail!("polar mode needs a lookup table");
        }
        let inner = OwnedMapper::with_optional_lut(mode, config, lut)
            .with_context(|| format!("{} mapper", mode.name()))?;
        Ok(Self { inner })
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.inner.mode()
    }

    /// Computes the layers of one scan. An error (which this type's own storage and table
    /// never cause) leaves no stale layers behind being taken for this scan's: it is returned.
    ///
    /// Both modes run gridcore's AVX2 copy where the CPU has AVX2, FMA and BMI1/2 (the same
    /// bits; `GRIDCORE_NO_AVX2=1` in the environment keeps the baseline code).
    pub fn compute(&mut self, points: &StridedPoints<'_>) -> Result<ScanStats> {
        let mode = self.mode();
        fastest_compute(&mut self.inner, points).with_context(|| format!("{} mapper", mode.name()))
    }

    /// Computes the layers of one scan split into `parts` parts (1 to 16) run on the calling
    /// thread and rayon's current pool ([`Rayon`]): the same bits as [`Mapper::compute`]. In
    /// exact mode each part beyond the first takes 6 MB of extra storage, made on the first
    /// call; polar mode takes none.
    pub fn compute_parallel(
        &mut self,
        points: &StridedPoints<'_>,
        parts: usize,
    ) -> Result<ScanStats> {
        let mode = self.mode();
        self.inner
            .compute_parallel(points, parts, &Rayon)
            .with_context(|| format!("{} mapper, {parts} parts", mode.name()))
    }

    /// The layers of the last scan.
    pub fn layers(&self) -> GridLayers<'_> {
        self.inner.layers()
    }

    /// Number of entries of the polar lookup table, in polar mode.
    pub fn lut_entries(&self) -> Option<usize> {
        self.inner.lut().map(|lut| lut.entries())
    }

    /// Bytes of storage this mapper holds, by part.
    pub fn footprint(&self) -> Footprint {
        self.inner.footprint()
    }
}

/// [`OwnedMapper::compute`], or its AVX2 copy where [`gridcore::isa::avx2_available`].
fn fastest_compute(
    mapper: &mut OwnedMapper,
    points: &StridedPoints<'_>,
) -> Result<ScanStats, gridcore::Error> {
    #[cfg(target_arch = "x86_64")]
    if gridcore::isa::avx2_available() {
        // SAFETY: the CPU has every target feature of the copy (detected at run time).
        return unsafe { mapper.compute_avx2(points) };
    }
    mapper.compute(points)
}

/// `task.run()`, or its AVX2 copy ([`gridcore::Task::avx2`]) where
/// [`gridcore::isa::avx2_available`].
fn run_task<T: gridcore::Task>(task: &mut T) {
    #[cfg(target_arch = "x86_64")]
    if let Some(run) = task.avx2().filter(|_| gridcore::isa::avx2_available()) {
        // SAFETY: the CPU has every target feature of the copy (detected at run time).
        return unsafe { run(task) };
    }
    task.run()
}
