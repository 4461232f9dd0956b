//! The mapper that owns its storage (feature `alloc`): what a hosted user wants from
//! [`GridMapper`], with every allocation fallible, so that the CLI, the C ABI and the Python
//! binding share one implementation instead of three copies that drift.

use crate::layers::{GridLayers, ScanStats, LAYERS_LEN};
use crate::mapper::{GridMapper, MapperConfig, Mode, SCRATCH_LEN};
use crate::parallel::{parallel_extra_len, Parallel};
use crate::points::StridedPoints;
use crate::polar::{PolarConfig, PolarGrid, PolarLut};
use crate::Error;
use alloc::boxed::Box;
use alloc::sync::Arc;
use alloc::vec::Vec;

/// A polar lookup table on the heap, shared read-only by any number of mappers (and threads).
pub type SharedLut = Arc<PolarLut<Box<[u32]>>>;

/// Builds the default polar lookup table on the heap (7.2 MB, about half a second in a release
/// build), ready to share between [`OwnedMapper::with_lut`] mappers.
pub fn shared_lut(config: PolarConfig) -> Result<SharedLut, Error> {
    Ok(Arc::new(PolarLut::new_boxed(config)?))
}

/// A [`GridMapper`] with heap storage (14 MB; in polar mode 3.3 MB more for its polar grid, and
/// the shareable lookup table), reused scan after scan.
///
/// Every allocation is fallible: a failed one is [`Error::OutOfMemory`], never an abort. After
/// construction, [`OwnedMapper::compute`] allocates nothing; [`OwnedMapper::compute_parallel`]
/// allocates once per larger part count in exact mode (6 MB per part beyond the first), and
/// never in polar mode.
///
/// ```
/// use gridcore::{MapperConfig, Mode, OwnedMapper, StridedPoints};
/// let bytes: Vec<u8> = [3.0f32, 0.0, -1.0, 0.5].iter().flat_map(|v| v.to_ne_bytes()).collect();
/// let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
/// let mut mapper = OwnedMapper::new(Mode::Exact, MapperConfig::default()).unwrap();
/// assert_eq!(mapper.compute(&points).unwrap().used, 1);
/// ```
#[derive(Debug)]
pub struct OwnedMapper {
    mapper: GridMapper<Box<[f32]>, Box<[u32]>>,
    polar: Option<(SharedLut, PolarGrid<Box<[f32]>>)>,
    /// Storage of the parts beyond the first of [`OwnedMapper::compute_parallel`], grown on
    /// the first call with more parts than before.
    extra: Vec<f32>,
}

impl OwnedMapper {
    /// A mapper for `mode`; in polar mode it builds a lookup table of its own (about half a
    /// second). To share one table between mappers, use [`OwnedMapper::with_lut`].
    pub fn new(mode: Mode, config: MapperConfig) -> Result<Self, Error> {
        match mode {
            Mode::Exact => Self::from_parts(config, None),
            Mode::Polar => Self::with_lut(config, shared_lut(PolarConfig::default())?),
        }
    }

    /// A polar-mode mapper that uses `lut` (which it keeps alive).
    pub fn with_lut(config: MapperConfig, lut: SharedLut) -> Result<Self, Error> {
        Self::from_parts(config, Some(lut))
    }

    /// A mapper in `mode` that takes `lut` in polar mode ([`Error::InvalidConfig`] when polar
    /// mode has none; exact mode ignores it).
    pub fn with_optional_lut(
        mode: Mode,
        config: MapperConfig,
        lut: Option<SharedLut>,
    ) -> Result<Self, Error> {
        match (mode, lut) {
            (Mode::Exact, _) => Self::from_parts(config, None),
            (Mode::Polar, Some(lut)) => Self::with_lut(config, lut),
            (Mode::Polar, None) => Err(Error::InvalidConfig),
        }
    }

    fn from_parts(config: MapperConfig, lut: Option<SharedLut>) -> Result<Self, Error> {
        let mapper = GridMapper::new_boxed(config)?;
        let polar = match lut {
            Some(lut) => {
                let grid = PolarGrid::new_boxed(lut.config())?;
                Some((lut, grid))
            }
            None => None,
        };
        Ok(Self {
            mapper,
            polar,
            extra: Vec::new(),
        })
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        match self.polar {
            Some(_) => Mode::Polar,
            None => Mode::Exact,
        }
    }

    /// The settings.
    pub fn config(&self) -> MapperConfig {
        self.mapper.config()
    }

    /// The polar lookup table (polar mode).
    pub fn lut(&self) -> Option<&SharedLut> {
        self.polar.as_ref().map(|(lut, _)| lut)
    }

    /// Computes the five layers of one scan on the calling thread.
    pub fn compute(&mut self, points: &StridedPoints<'_>) -> Result<ScanStats, Error> {
        match &mut self.polar {
            Some((lut, grid)) => self.mapper.compute_polar(points, lut, grid),
            None => self.mapper.compute_exact(points),
        }
    }

    /// [`OwnedMapper::compute`] compiled for AVX2 ([`GridMapper::compute_polar_avx2`] and
    /// [`GridMapper::compute_exact_avx2`], the same bits).
    ///
    /// # Safety
    ///
    /// The CPU must have every feature of [`AVX2_FEATURES`](crate::isa::AVX2_FEATURES), as
    /// [`avx2_available`](crate::isa::avx2_available) finds out; called from code compiled
    /// without them, it takes `unsafe`:
    ///
    /// ```
    /// # use gridcore::{Mode, MapperConfig, OwnedMapper, StridedPoints};
    /// # let mut mapper = OwnedMapper::new(Mode::Polar, MapperConfig::default()).unwrap();
    /// # let points = StridedPoints::from_kitti_bytes(&[]).unwrap();
    /// # #[cfg(target_arch = "x86_64")] {
    /// let stats = if gridcore::isa::avx2_available() {
    ///     // SAFETY: the CPU has the copy's target features.
    ///     unsafe { mapper.compute_avx2(&points) }
    /// } else {
    ///     mapper.compute(&points)
    /// };
    /// # assert_eq!(stats.unwrap().points, 0);
    /// # }
    /// ```
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    pub fn compute_avx2(&mut self, points: &StridedPoints<'_>) -> Result<ScanStats, Error> {
        match &mut self.polar {
            Some((lut, grid)) => self.mapper.compute_polar_avx2(points, lut, grid),
            None => self.mapper.compute_exact_avx2(points),
        }
    }

    /// Computes the layers of one scan split into `parts` parts (1 to
    /// [`MAX_PARTS`](crate::MAX_PARTS)) that `parallel` runs: the same bits as
    /// [`OwnedMapper::compute`]. Exact mode grows its part storage on the first call with more
    /// parts than before ([`Error::OutOfMemory`] when that fails, the mapper unchanged).
    pub fn compute_parallel<P: Parallel>(
        &mut self,
        points: &StridedPoints<'_>,
        parts: usize,
        parallel: &P,
    ) -> Result<ScanStats, Error> {
        let config = self
            .polar
            .as_ref()
            .map_or(PolarConfig::default(), |(lut, _)| lut.config());
        let need = parallel_extra_len(self.mode(), parts, config)?;
        if self.extra.len() < need {
            self.extra
                .try_reserve_exact(need - self.extra.len())
                .map_err(|_| Error::OutOfMemory)?;
            self.extra.resize(need, 0.0);
        }
        match &mut self.polar {
            Some((lut, grid)) => self.mapper.compute_polar_parallel(
                points,
                lut,
                grid,
                &mut self.extra,
                parts,
                parallel,
            ),
            None => self
                .mapper
                .compute_exact_parallel(points, &mut self.extra, parts, parallel),
        }
    }

    /// The layers of the last computed scan (empty layers before the first).
    pub fn layers(&self) -> GridLayers<'_> {
        self.mapper.layers()
    }

    /// Bytes of storage this mapper holds, by part.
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
            parts: self.extra.len() * 4,
        }
    }
}

/// Storage of an [`OwnedMapper`] in bytes, by part.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct Footprint {
    /// The five layers ([`LAYERS_LEN`] `f32`).
    pub layers: usize,
    /// Point counts and touched-cell list ([`SCRATCH_LEN`] `u32`).
    pub scratch: usize,
    /// The polar grid (polar mode).
    pub polar_grid: usize,
    /// The polar lookup table (polar mode; one table can serve many mappers).
    pub lut: usize,
    /// The part storage of [`OwnedMapper::compute_parallel`] (exact mode, after a call in
    /// several parts).
    pub parts: usize,
}

impl Footprint {
    /// All parts together.
    pub fn total(&self) -> usize {
        self.layers + self.scratch + self.polar_grid + self.lut + self.parts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::CELLS;
    use crate::layers::Layer;
    use crate::parallel::Sequential;
    use std::vec::Vec;

    fn scan() -> Vec<u8> {
        let mut bytes = Vec::new();
        for k in 0..2000u32 {
            let a = k as f32 * 0.0031;
            let r = 2.0 + (k % 97) as f32 * 0.4;
            for v in [r * a.cos(), r * a.sin(), -1.5 + (k % 7) as f32 * 0.3, 0.25] {
                bytes.extend_from_slice(&v.to_ne_bytes());
            }
        }
        bytes
    }

    #[test]
    fn the_owned_mapper_computes_what_the_caller_storage_one_does() {
        let bytes = scan();
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        let config = MapperConfig::default().with_height_offset(0.5);
        let lut = shared_lut(PolarConfig::default()).unwrap();
        for mode in [Mode::Exact, Mode::Polar] {
            let mut owned =
                OwnedMapper::with_optional_lut(mode, config, Some(lut.clone())).unwrap();
            assert_eq!(owned.mode(), mode);
            let mut plain = GridMapper::new(
                std::vec![0.0f32; LAYERS_LEN],
                std::vec![0u32; SCRATCH_LEN],
                config,
            )
            .unwrap();
            let mut grid = PolarGrid::new_boxed(PolarConfig::default()).unwrap();
            let want = plain
                .compute(&points, mode, Some((&*lut, &mut grid)))
                .unwrap();
            assert_eq!(owned.compute(&points).unwrap(), want);
            let bits =
                |l: GridLayers<'_>| l.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(owned.layers()), bits(plain.layers()), "{mode:?}");
            assert_eq!(
                owned.compute_parallel(&points, 3, &Sequential).unwrap(),
                want
            );
            assert_eq!(
                bits(owned.layers()),
                bits(plain.layers()),
                "{mode:?} in parts"
            );
            let f = owned.footprint();
            assert_eq!(
                f.parts,
                if mode == Mode::Exact {
                    2 * 3 * CELLS * 4
                } else {
                    0
                }
            );
            assert!(owned
                .layers()
                .layer(Layer::Observability)
                .iter()
                .any(|&o| o > 0.0));
        }
    }

    #[test]
    fn polar_mode_without_a_table_and_too_many_parts_are_refused() {
        assert_eq!(
            OwnedMapper::with_optional_lut(Mode::Polar, MapperConfig::default(), None).err(),
            Some(Error::InvalidConfig)
        );
        let mut m = OwnedMapper::new(Mode::Exact, MapperConfig::default()).unwrap();
        let bytes = scan();
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        assert_eq!(
            m.compute_parallel(&points, crate::MAX_PARTS + 1, &Sequential)
                .err(),
            Some(Error::InvalidConfig)
        );
        assert_eq!(m.footprint().parts, 0, "a refused call allocates nothing");
    }
}
