//! gridcore: multi-layer bird's-eye grid maps from single LiDAR scans, in `no_std` Rust with no
//! allocation and no panics.
//!
//! A scan of points (read in place through [`StridedPoints`]) becomes five `f32` layers on a
//! 501 x 1001 grid of 0.1 m cells around the sensor (see [`geometry`] for the conventions):
//! mean intensity, min and max detected height, observability (ray transmissions) and min
//! observed height. [`GridMapper`] computes them into storage the caller provides once, either
//! with exact ray casting ([`Mode::Exact`]) or the polar lookup-table method ([`Mode::Polar`]).
//!
//! ```
//! use gridcore::{GridMapper, Layer, MapperConfig, StridedPoints, LAYERS_LEN, SCRATCH_LEN};
//! // One point 3 m ahead, 1 m below the sensor, remission 0.5 (KITTI .bin layout).
//! let mut bytes = Vec::new();
//! for v in [3.0f32, 0.0, -1.0, 0.5] {
//!     bytes.extend_from_slice(&v.to_ne_bytes());
//! }
//! let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
//! let mut mapper = GridMapper::new(
//!     vec![0.0f32; LAYERS_LEN],
//!     vec![0u32; SCRATCH_LEN],
//!     MapperConfig::default(),
//! )
//! .unwrap();
//! let stats = mapper.compute_exact(&points).unwrap();
//! assert_eq!(stats.used, 1);
//! let cell = gridcore::cell_of(3.0, 0.0).unwrap();
//! assert_eq!(mapper.layers().get(Layer::Intensity, cell), 0.5);
//! // The ray passes the 30 cells from the sensor's cell up to the point's.
//! let obs = mapper.layers().layer(Layer::Observability);
//! assert_eq!(obs.iter().sum::<f32>(), 30.0);
//! ```
//!
//! Labelled scans become semantic grids through [`ClassCounts`] (per-cell class counts, with
//! points streamed through an optional `nalgebra` isometry for multi-scan aggregation) and the
//! weighted argmax of [`encode_cell`]; [`ConfusionMatrix`] scores predictions with per-class IoU.
//!
//! With the `alloc` feature, [`OwnedMapper`] owns its storage (and shares a polar table,
//! [`SharedLut`]), and `new_boxed` constructors ([`GridMapper::new_boxed`],
//! [`PolarLut::new_boxed`], [`PolarGrid::new_boxed`], [`ClassCounts::new_boxed`]) take the
//! storage from the heap, reporting allocation failure as [`Error::OutOfMemory`].
//! The `std` feature (for hosted targets; implies `alloc`) uses std's square root instead of
//! libm's in polar mode: the same results, but no legacy-SSE instruction inside AVX code.
//!
//! Minimum supported Rust version: 1.88 (`slice::as_chunks`); tested with 1.95.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

#[cfg(feature = "alloc")]
extern crate alloc;

// First: its macro is used by the modules after it.
#[macro_use]
pub mod isa;
#[cfg(feature = "alloc")]
mod boxed;
mod confusion;
mod encode;
mod error;
mod exact;
pub mod geometry;
pub mod labels;
mod layers;
mod mapper;
#[cfg(feature = "alloc")]
mod owned;
pub mod parallel;
mod points;
pub mod polar;
mod sparse;

pub use confusion::ConfusionMatrix;
pub use encode::{encode_cell, ClassCounts, CountStats, Select, CLASS_COUNTS_LEN};
pub use error::Error;
pub use geometry::{cell_of, CellIndex, Position, CELLS, COLS, ROWS, SENSOR_CELL};
pub use labels::{LabelMap, CLASSES, CLASS_NAMES, UNLABELED};
pub use layers::{GridLayers, Layer, ScanStats, LAYERS_LEN, LAYER_COUNT};
pub use mapper::{GridMapper, MapperConfig, Mode, SCRATCH_LEN};
pub use nalgebra;
#[cfg(feature = "alloc")]
pub use owned::{shared_lut, Footprint, OwnedMapper, SharedLut};
pub use parallel::{parallel_extra_len, Parallel, Sequential, Task, MAX_PARTS};
pub use points::{Point, PointLayout, StridedPoints};
pub use polar::{PolarConfig, PolarGrid, PolarLut, DEFAULT_LUT_LEN};
