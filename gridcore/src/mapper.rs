//! The reusable grid mapper: computes the five layers of one scan after another into storage
//! it was given once, allocating nothing.

use crate::exact::exact_rays;
#[cfg(target_arch = "x86_64")]
use crate::exact::exact_rays_avx2;
use crate::geometry::CELLS;
use crate::layers::{GridLayers, Layer, ScanStats, LAYERS_LEN};
use crate::points::StridedPoints;
use crate::polar::{PolarGrid, PolarLut};
use crate::sparse::Sparse;
use crate::Error;

/// [`GridMapper::compute_exact`] and its AVX2 copy: the rays, then the sparse layers, each copy
/// calling those of its own instruction set.
macro_rules! exact_steps {
    ($(#[$m:meta])* $v:vis fn $name:ident($exact_rays:ident, $compute:ident)) => {
        $(#[$m])*
        $v fn $name(&mut self, points: &StridedPoints<'_>) -> Result<ScanStats, Error> {
            let Scan {
                sparse: mut sp,
                obs,
                minh,
                offset,
            } = self.scan()?;
            // The rays first (they ran slower after the sparse layers: `docs/performance-log.md`,
            // "Exact mode's rays first"). They sort the points by azimuth in the sparse layers'
            // per-cell counts, which are free until then.
            sp.with_ray_space(|space| $exact_rays(points, obs, minh, offset, space));
            let stats = sp.$compute(points);
            self.touched = sp.touched();
            Ok(stats)
        }
    };
}

/// [`GridMapper::compute_polar`] and its AVX2 copy: the steps of a polar scan, each copy
/// calling the sparse layers, the ray ends and the remap of its own instruction set.
macro_rules! polar_steps {
    ($(#[$m:meta])* $v:vis fn $name:ident($compute:ident, $add_scan:ident, $remap:ident)) => {
        $(#[$m])*
        $v fn $name<E, B>(
            &mut self,
            points: &StridedPoints<'_>,
            lut: &PolarLut<E>,
            grid: &mut PolarGrid<B>,
        ) -> Result<ScanStats, Error>
        where
            E: AsRef<[u32]>,
            B: AsRef<[f32]> + AsMut<[f32]>,
        {
            if lut.config() != grid.config() {
                return Err(Error::LutMismatch);
            }
            lut.check_storage()?;
            grid.check_storage()?;
            let height_offset = self.config.height_offset_m + 0.0;
            let Scan {
                sparse: mut sp,
                obs,
                minh,
                ..
            } = self.scan()?;
            let stats = sp.$compute(points);
            let touched = sp.touched();
            grid.$add_scan(points, height_offset);
            grid.$remap(lut, obs, minh);
            self.touched = touched;
            Ok(stats)
        }
    };
}

/// How the dense layers (observability, min observed height) are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Per-ray cartesian traversal: the reference.
    Exact,
    /// Polar accumulation remapped through a lookup table: the paper's fast method.
    Polar,
}

impl Mode {
    /// `"exact"` or `"polar"`.
    pub const fn name(self) -> &'static str {
        match self {
            Mode::Exact => "exact",
            Mode::Polar => "polar",
        }
    }
}

impl core::str::FromStr for Mode {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "exact" => Ok(Mode::Exact),
            "polar" => Ok(Mode::Polar),
            _ => Err(Error::InvalidConfig),
        }
    }
}

/// Settings of a mapper.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[non_exhaustive]
pub struct MapperConfig {
    /// Added to every stored height \[m\]: 0 keeps heights in the sensor frame; the sensor's
    /// height above the ground (1.73 m on the KITTI car) makes them heights above the ground.
    pub height_offset_m: f32,
}

impl MapperConfig {
    /// Sets the height offset \[m\].
    pub fn with_height_offset(mut self, metres: f32) -> Self {
        self.height_offset_m = metres;
        self
    }
}

/// Length in `u32` elements of the mapper's scratch buffer: per-cell point counts (in exact
/// mode, before the sparse layers, space for the points sorted by azimuth) and the list of
/// cells the current scan touched.
pub const SCRATCH_LEN: usize = 2 * CELLS;

/// Computes grid maps into caller-provided storage: a layer buffer of [`LAYERS_LEN`] `f32`
/// (10.0 MB) and a scratch buffer of [`SCRATCH_LEN`] `u32` (4.0 MB). Both lengths are checked
/// in [`GridMapper::new`], and again on every scan (storage whose `AsMut` slice shrinks later
/// gives [`Error::BufferTooShort`]); no method panics.
///
/// Per scan, only the cells the previous scan touched are reset for the sparse layers, and the
/// dense layers are rewritten whole.
#[derive(Debug)]
pub struct GridMapper<F, U> {
    pub(crate) layers: F,
    pub(crate) scratch: U,
    pub(crate) touched: usize,
    config: MapperConfig,
}

impl<F, U> GridMapper<F, U>
where
    F: AsRef<[f32]> + AsMut<[f32]>,
    U: AsRef<[u32]> + AsMut<[u32]>,
{
    /// Takes the storage and initialises it to an empty map. Fails with
    /// [`Error::BufferTooShort`] when `layers` holds fewer than [`LAYERS_LEN`] values or
    /// `scratch` fewer than [`SCRATCH_LEN`], and with [`Error::InvalidConfig`] for a non-finite
    /// height offset.
    pub fn new(mut layers: F, mut scratch: U, config: MapperConfig) -> Result<Self, Error> {
        if !config.height_offset_m.is_finite() {
            return Err(Error::InvalidConfig);
        }
        let l = layers
            .as_mut()
            .get_mut(..LAYERS_LEN)
            .ok_or(Error::BufferTooShort)?;
        for layer in Layer::ALL {
            l[layer.offset()..layer.offset() + CELLS].fill(layer.empty_value());
        }
        scratch
            .as_mut()
            .get_mut(..SCRATCH_LEN)
            .ok_or(Error::BufferTooShort)?
            .fill(0);
        Ok(Self {
            layers,
            scratch,
            touched: 0,
            config,
        })
    }

    /// The settings.
    pub fn config(&self) -> MapperConfig {
        self.config
    }

    /// The layers of the last computed scan (empty before the first).
    pub fn layers(&self) -> GridLayers<'_> {
        // Length checked in `new`.
        GridLayers::new(self.layers.as_ref()).unwrap_or(GridLayers::EMPTY)
    }

    /// Gives back the storage.
    pub fn into_parts(self) -> (F, U) {
        (self.layers, self.scratch)
    }

    /// The storage of one scan, checked: the sparse layers over the previous scan's touched
    /// cells, the two dense planes and the height offset in f64. (`+ 0.0`: a -0.0 offset is
    /// +0.0, so no height is -0.0; see `parallel`.)
    pub(crate) fn scan(&mut self) -> Result<Scan<'_>, Error> {
        let offset = f64::from(self.config.height_offset_m) + 0.0;
        let Planes {
            sparse,
            obs,
            minh,
            counts,
            touched,
        } = split(&mut self.layers, &mut self.scratch)?;
        Ok(Scan {
            sparse: Sparse::new(sparse, counts, touched, self.touched, offset),
            obs,
            minh,
            offset,
        })
    }

    exact_steps! {
    /// Computes all five layers of `points` with exact ray casting. Fails only with
    /// [`Error::BufferTooShort`] when the storage has shrunk since [`GridMapper::new`].
    pub fn compute_exact(exact_rays, compute)
    }

    exact_steps! {
    /// [`GridMapper::compute_exact`] compiled for AVX2 (see [`crate::isa`]): the same bits.
    ///
    /// # Safety
    ///
    /// The CPU must have every feature of [`AVX2_FEATURES`](crate::isa::AVX2_FEATURES), as
    /// [`avx2_available`](crate::isa::avx2_available) (`std`) finds out; called from code
    /// compiled without them, it takes `unsafe`.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    pub fn compute_exact_avx2(exact_rays_avx2, compute_avx2)
    }

    polar_steps! {
    /// Computes all five layers of `points`, the dense ones with the polar method. `grid` is the
    /// mapper's polar state and `lut` the shared table; both must have the same configuration
    /// ([`Error::LutMismatch`] otherwise).
    pub fn compute_polar(compute, add_scan, remap)
    }

    polar_steps! {
    /// [`GridMapper::compute_polar`] compiled for AVX2 (see [`crate::isa`]): the same bits.
    ///
    /// # Safety
    ///
    /// The CPU must have every feature of [`AVX2_FEATURES`](crate::isa::AVX2_FEATURES), as
    /// [`avx2_available`](crate::isa::avx2_available) (`std`) finds out; called from code
    /// compiled without them, it takes `unsafe`.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
    pub fn compute_polar_avx2(compute_avx2, add_scan_avx2, remap_avx2)
    }

    /// Computes the layers of `points` in `mode`; `polar` is needed for [`Mode::Polar`]
    /// ([`Error::InvalidConfig`] when it is `None`).
    pub fn compute<E, B>(
        &mut self,
        points: &StridedPoints<'_>,
        mode: Mode,
        polar: Option<(&PolarLut<E>, &mut PolarGrid<B>)>,
    ) -> Result<ScanStats, Error>
    where
        E: AsRef<[u32]>,
        B: AsRef<[f32]> + AsMut<[f32]>,
    {
        match (mode, polar) {
            (Mode::Exact, _) => self.compute_exact(points),
            (Mode::Polar, Some((lut, grid))) => self.compute_polar(points, lut, grid),
            (Mode::Polar, None) => Err(Error::InvalidConfig),
        }
    }
}

/// One scan's storage as [`GridMapper::scan`] hands it out.
pub(crate) struct Scan<'a> {
    pub(crate) sparse: Sparse<'a>,
    pub(crate) obs: &'a mut [f32],
    pub(crate) minh: &'a mut [f32],
    pub(crate) offset: f64,
}

/// The storage of one scan, split into the parts each step writes.
pub(crate) struct Planes<'a> {
    /// Intensity, min and max detected height (`3 * CELLS`).
    pub(crate) sparse: &'a mut [f32],
    pub(crate) obs: &'a mut [f32],
    pub(crate) minh: &'a mut [f32],
    /// The scratch: per-cell counts, then the touched-cell list (`CELLS` each).
    pub(crate) counts: &'a mut [u32; CELLS],
    pub(crate) touched: &'a mut [u32],
}

/// The parts of the storage, checked on every scan: `AsMut` may hand out a shorter slice than
/// it did in [`GridMapper::new`].
pub(crate) fn split<'a, F: AsMut<[f32]>, U: AsMut<[u32]>>(
    layers: &'a mut F,
    scratch: &'a mut U,
) -> Result<Planes<'a>, Error> {
    let l = layers
        .as_mut()
        .get_mut(..LAYERS_LEN)
        .ok_or(Error::BufferTooShort)?;
    let scratch = scratch
        .as_mut()
        .get_mut(..SCRATCH_LEN)
        .ok_or(Error::BufferTooShort)?;
    // In bounds: l holds exactly LAYERS_LEN = 5 * CELLS values.
    let (sparse, dense) = l.split_at_mut(Layer::Observability.offset());
    let (obs, minh) = dense.split_at_mut(CELLS);
    // Always `Some`: the scratch holds exactly SCRATCH_LEN = 2 * CELLS values.
    let (counts, touched) = scratch
        .split_first_chunk_mut::<CELLS>()
        .ok_or(Error::BufferTooShort)?;
    Ok(Planes {
        sparse,
        obs,
        minh,
        counts,
        touched,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::cell_of;
    use std::{vec, vec::Vec};

    #[test]
    fn a_cell_keeps_the_sign_of_a_negative_zero_intensity() {
        // Two points in one cell and one in another, all with intensity -0.0: the sums must
        // stay -0.0 (a sum started from +0.0 would give +0.0), then the same after a second
        // scan over the same storage.
        let mut bytes = Vec::new();
        for p in [
            [3.0f32, 0.0, -1.0, -0.0],
            [3.01, 0.01, -1.2, -0.0],
            [5.0, 2.0, 0.5, -0.0],
        ] {
            for v in p {
                bytes.extend_from_slice(&v.to_ne_bytes());
            }
        }
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        let mut mapper = GridMapper::new(
            vec![0.0f32; LAYERS_LEN],
            vec![0u32; SCRATCH_LEN],
            MapperConfig::default(),
        )
        .unwrap();
        for _ in 0..2 {
            mapper.compute_exact(&points).unwrap();
            for (x, y) in [(3.0, 0.0), (5.0, 2.0)] {
                let v = mapper
                    .layers()
                    .get(Layer::Intensity, cell_of(x, y).unwrap());
                assert_eq!(
                    v.to_bits(),
                    (-0.0f32).to_bits(),
                    "intensity {v} at ({x}, {y})"
                );
            }
        }
    }

    /// KITTI records of one point at the centre of each cell of `rows` (all columns), the
    /// cells' centres taken from the grid's definition: x from column 0's left edge at
    /// -50.05 m, y from row 0's top edge at 25.05 m, 0.1 m cells. `doubles`: the first cells
    /// of each row get a second point.
    fn rows_of_points(rows: core::ops::Range<usize>, doubles: usize) -> Vec<u8> {
        let mut bytes = Vec::new();
        for row in rows {
            for col in 0..crate::geometry::COLS {
                let (x, y) = (
                    -50.05 + (col as f64 + 0.5) * 0.1,
                    25.05 - (row as f64 + 0.5) * 0.1,
                );
                for k in 0..1 + usize::from(col < doubles) {
                    let p = [x as f32, y as f32, -1.0 + 0.25 * k as f32, (row + k) as f32];
                    for v in p {
                        bytes.extend_from_slice(&v.to_ne_bytes());
                    }
                }
            }
        }
        bytes
    }

    /// The sparse layers of a scan after others, on reused storage, equal those of the scan
    /// alone on fresh storage, bit for bit: scans of many cells after few and the other way
    /// round, an empty one, and after exact mode's rays borrowed the counts (every other scan
    /// here: its first rows, where `few` and `big` have cells and `wide` has none).
    #[test]
    fn reused_sparse_layers_equal_fresh_ones_whatever_the_scans_before() {
        let cols = crate::geometry::COLS;
        let big = rows_of_points(0..320, 3);
        let wide = rows_of_points(200..400, 0);
        let few = rows_of_points(0..1, 5);
        let none = Vec::new();
        let scans: [(&[u8], usize); 9] = [
            (&big, 320 * cols),
            (&wide, 200 * cols),
            (&few, cols),
            (&big, 320 * cols),
            (&few, cols),
            (&wide, 200 * cols),
            (&few, cols),
            (&big, 320 * cols),
            (&none, 0),
        ];
        let fresh = || {
            (
                vec![f32::NAN; 3 * CELLS],
                vec![0u32; CELLS],
                vec![0u32; CELLS],
            )
        };
        let (mut planes, mut counts, mut list) = fresh();
        let mut previous = 0;
        for (k, &(bytes, cells)) in scans.iter().enumerate() {
            let points = StridedPoints::from_kitti_bytes(bytes).unwrap();
            let counts_arr: &mut [u32; CELLS] = (&mut counts[..]).try_into().unwrap();
            let mut sparse = Sparse::new(&mut planes, counts_arr, &mut list, previous, 0.0);
            if k % 2 == 1 {
                sparse.with_ray_space(|space| {
                    space[..3 * cols].fill(0x7fc0_0001);
                    3 * cols
                });
            }
            let stats = sparse.compute(&points);
            previous = sparse.touched();
            assert_eq!(previous, cells, "scan {k}: cells touched");
            let (mut p2, mut c2, mut l2) = fresh();
            let c2_arr: &mut [u32; CELLS] = (&mut c2[..]).try_into().unwrap();
            let mut alone = Sparse::new(&mut p2, c2_arr, &mut l2, 0, 0.0);
            assert_eq!(alone.compute(&points), stats, "scan {k}");
            let differ = planes
                .iter()
                .zip(&p2)
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count();
            assert_eq!(
                differ, 0,
                "scan {k}: values that differ from the scan alone"
            );
        }
    }
}
