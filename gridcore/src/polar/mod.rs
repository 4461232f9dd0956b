//! Polar ray accumulation and the polar-to-cartesian lookup table (the paper's method, after
//! Homm et al. 2010).
//!
//! Every ray falls into one azimuth bin. Within its bin a ray passes every range bin that lies
//! wholly between the sensor and its point, so per scan it costs O(1): the bin where it ends is
//! counted, and one backward pass per azimuth turns "rays ending here" into "rays passing here"
//! (a suffix sum) and "steepest ray ending here" into "steepest ray passing here" (a suffix min).
//!
//! The lookup table, built once, lists for every cartesian cell the polar bins that overlap it,
//! each with a weight. The weights turn polar counts into an estimate of the exact transmission
//! count: rays of one bin spread over its arc width `r * dtheta`, and a ray of azimuth `theta`
//! crosses `(|cos theta| + |sin theta|) / c` cells per metre, so a bin contributes
//! `count * (|cos| + |sin|) / (c * dtheta) * integral over (cell ∩ bin) of dA / r` to a cell.
//! The integral is taken by supersampling each cell; samples are binned with the same function
//! as scan points. The estimate is rounded to a whole number of rays, as the exact layer counts
//! them. Heights are the minimum over the overlapping bins of each bin's lowest passing height
//! (NaN where the rounded count is 0).
//!
//! Here: the configuration and the binning both sides share; `table` (the lookup table, built
//! once), `grid` (a mapper's bin plane, one scan's rays and the suffix pass) and `remap` (the
//! cells from the bins through the table).

use crate::geometry::{floor_f32, CellIndex, CELLS, CELL_SIZE_M, X_MIN_M, Y_MAX_M};
use crate::points::{PointChunk, StridedPoints, CHUNK};
use crate::Error;

mod grid;
mod remap;
mod table;
#[cfg(test)]
mod tests;

pub use grid::PolarGrid;
pub use table::{PolarLut, BLOCK_CELLS, DEFAULT_LUT_LEN, GROUP_CELLS};
// The table's layout, for the grid and the remap (through `use super::*`).
use table::*;
// For `mapper` and `parallel`.
pub(crate) use grid::{add_scan, Parts, Tables};
pub(crate) use remap::remap_cells;
#[cfg(target_arch = "x86_64")]
pub(crate) use {grid::add_scan_avx2, remap::remap_cells_avx2};

/// Azimuth bins per sector of the bin plane (see [`PolarConfig::bins`]).
pub(crate) const SECTOR: usize = 16;
/// Most sectors: 65536 azimuth bins.
const MAX_SECTORS: usize = 65536 / SECTOR;

/// Bits of a packed table entry that hold the polar bin index.
const BIN_BITS: u32 = 22;
/// Bits of a packed table entry that hold the quantised weight.
const WEIGHT_BITS: u32 = 32 - BIN_BITS;
const BIN_MASK: u32 = (1 << BIN_BITS) - 1;
const WEIGHT_MASK: u32 = (1 << WEIGHT_BITS) - 1;
/// A quantised weight `q` stands for `q / WEIGHT_SCALE`; weights are clamped to `[0, 4)`.
const WEIGHT_SCALE: f64 = (1u32 << (WEIGHT_BITS - 2)) as f64;
/// Most distinct polar bins one cell may gather.
const MAX_BINS_PER_CELL: usize = 4096;
/// Most supersamples per cell edge.
const MAX_SAMPLES_PER_EDGE: usize = 64;

/// Resolution of the polar grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PolarConfig {
    /// Number of azimuth bins over a full turn, 16 to 65536.
    pub azimuth_bins: u32,
    /// Length of a range bin \[m\], 0.02 to 1.
    pub range_bin_m: f32,
}

impl Default for PolarConfig {
    fn default() -> Self {
        Self {
            azimuth_bins: 1024,
            range_bin_m: 0.1,
        }
    }
}

impl PolarConfig {
    /// Checks the ranges documented on the fields and that the bins fit the table's index.
    pub fn check(&self) -> Result<(), Error> {
        let ok_az = (16..=65536).contains(&self.azimuth_bins);
        let ok_r = self.range_bin_m >= 0.02 && self.range_bin_m <= 1.0;
        if ok_az && ok_r && self.full_bins() < (1usize << BIN_BITS) {
            Ok(())
        } else {
            Err(Error::InvalidConfig)
        }
    }

    /// Number of range bins: enough to reach the grid's farthest corner. On a configuration
    /// that fails [`PolarConfig::check`] the value is meaningless but never a panic (it
    /// saturates at `usize::MAX`).
    pub fn range_bins(&self) -> usize {
        let corner = libm::sqrt(X_MIN_M * X_MIN_M + Y_MAX_M * Y_MAX_M);
        // A float-to-int cast saturates (and gives 0 for NaN).
        (libm::ceil(corner / f64::from(self.range_bin_m)) as usize).saturating_add(1)
    }

    /// Number of polar bins as stored (407,168 for the default configuration).
    ///
    /// The plane goes by sectors of 16 consecutive azimuth bins (the last may have fewer; its
    /// rows still take 16 bins), one after the other; a sector keeps only the range bins that a
    /// point inside the grid can fall into at its azimuths, plus one overflow row for the rays
    /// that end beyond them, which pass every kept bin (a sector along the grid's long axis
    /// keeps more than one across it; about 30 % of `azimuth_bins * (range_bins + 1)` fall
    /// away). Within a sector the bins are range-major, so that the per-scan suffix pass runs
    /// across the sector's azimuths at once. On a configuration that fails
    /// [`PolarConfig::check`] the value is meaningless but never a panic (`16 * sectors *
    /// (range_bins + 1)`, saturating).
    pub fn bins(&self) -> usize {
        if self.check().is_err() {
            return self.full_bins();
        }
        (0..self.sectors())
            .map(|s| SECTOR * (self.reach(s) + 1))
            .sum()
    }

    /// `16 * sectors * (range_bins + 1)`, saturating: the bins of a plane that kept them all.
    fn full_bins(&self) -> usize {
        (self.sectors().saturating_mul(SECTOR)).saturating_mul(self.range_bins().saturating_add(1))
    }

    /// Number of sectors of the bin plane.
    pub(crate) fn sectors(&self) -> usize {
        (self.azimuth_bins as usize).div_ceil(SECTOR)
    }

    /// Azimuth bins of sector `s`.
    #[inline(always)]
    pub(crate) fn sector_width(&self, s: usize) -> usize {
        (self.azimuth_bins as usize)
            .saturating_sub(s * SECTOR)
            .min(SECTOR)
    }

    /// Range bins kept for sector `s`: above any range bin that a point inside the grid falls
    /// into at the sector's azimuths, at most [`PolarConfig::range_bins`].
    ///
    /// The farthest grid point within the sector's azimuths, widened by 1e-3 rad on each side
    /// (the azimuth polynomial is within 1e-5 rad), is found on the grid's border (at the two
    /// edge azimuths or at a corner between them), in f64. A point's f32 range exceeds its
    /// true range by less than one range bin, so `floor(farthest / range_bin_m) + 2` bins hold
    /// every such point.
    pub(crate) fn reach(&self, s: usize) -> usize {
        use core::f64::consts::{PI, TAU};
        let a = f64::from(self.azimuth_bins);
        let first = (s * SECTOR) as f64;
        let width = self.sector_width(s) as f64;
        let lo = TAU * first / a - PI - 1e-3;
        let hi = TAU * (first + width) / a - PI + 1e-3;
        // Half extents of the grid (it is symmetric about the sensor).
        let (xm, ym) = (-X_MIN_M, Y_MAX_M);
        let border = |t: f64| {
            let (c, s) = (libm::fabs(libm::cos(t)), libm::fabs(libm::sin(t)));
            (xm / c).min(ym / s)
        };
        let mut far = border(lo).max(border(hi));
        let corner = libm::atan2(ym, xm);
        for base in [corner, PI - corner, -corner, corner - PI] {
            if [base - TAU, base, base + TAU]
                .iter()
                .any(|&c| lo <= c && c <= hi)
            {
                far = far.max(libm::sqrt(xm * xm + ym * ym));
            }
        }
        let bins = libm::floor(far / f64::from(self.range_bin_m)) as usize + 2;
        bins.min(self.range_bins())
    }

    /// Azimuth bin of a direction `(x, y)` not at the origin.
    #[inline(always)]
    fn azimuth_bin(&self, x: f32, y: f32) -> usize {
        let turns = azimuth_turns(x, y);
        let b = (turns * self.azimuth_bins as f32) as usize;
        b.min(self.azimuth_bins as usize - 1)
    }
}

/// The square root of `x`, correctly rounded (IEEE 754) either way: with the `std` feature the
/// compiler's own instruction, encoded for the build's target; without it libm's. (libm's x86
/// `sqrtf` is inline assembly in the legacy SSE encoding, so in a build for AVX,
/// `-C target-cpu=native`, every call paid an SSE/AVX transition and polar mode ran about 3x
/// slower; `docs/performance-log.md`.)
#[inline(always)]
fn sqrtf(x: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.sqrt()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sqrtf(x)
    }
}

/// Azimuth of `(x, y)` in turns, `[0, 1]`, 0 at -x, counter-clockwise; a polynomial atan2
/// (max error ~1e-5 rad), much cheaper than libm's and used alike for scans and the table.
#[inline(always)]
fn azimuth_turns(x: f32, y: f32) -> f32 {
    let ax = if x < 0.0 { -x } else { x };
    let ay = if y < 0.0 { -y } else { y };
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    let a = if hi > 0.0 { lo / hi } else { 0.0 };
    let s = a * a;
    let mut r = ((-0.046_496_475 * s + 0.159_314_22) * s - 0.327_622_76) * s * a + a;
    if ay > ax {
        r = core::f32::consts::FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = core::f32::consts::PI - r;
    }
    if y < 0.0 {
        r = -r;
    }
    r * (0.5 / core::f32::consts::PI) + 0.5
}

/// The polar bin `(azimuth, range)` of a point with range `r` \[m\]; range `range_bins` stands for
/// every range past the last bin.
#[inline(always)]
fn polar_bin(cfg: &PolarConfig, range_bins: usize, x: f32, y: f32, r: f32) -> (usize, usize) {
    let a = cfg.azimuth_bin(x, y);
    let j = (r / cfg.range_bin_m) as usize;
    (a, j.min(range_bins))
}
