//! The five layers of a grid map and a read-only view of them.

use crate::geometry::{CellIndex, CELLS};

/// The layers of a grid map, in storage order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(usize)]
pub enum Layer {
    /// Mean remission of the points in the cell; NaN when empty.
    Intensity = 0,
    /// Lowest z of the points in the cell \[m\]; NaN when empty.
    MinDetectedHeight = 1,
    /// Highest z of the points in the cell \[m\]; NaN when empty.
    MaxDetectedHeight = 2,
    /// Number of rays that pass through the cell (transmissions); 0 when none.
    Observability = 3,
    /// Lowest z at which any ray passes through the cell \[m\]; NaN when none.
    MinObservedHeight = 4,
}

impl Layer {
    /// All layers in storage order.
    pub const ALL: [Layer; LAYER_COUNT] = [
        Layer::Intensity,
        Layer::MinDetectedHeight,
        Layer::MaxDetectedHeight,
        Layer::Observability,
        Layer::MinObservedHeight,
    ];

    /// Short machine name (`intensity`, `min_detected_height`, ...).
    pub const fn name(self) -> &'static str {
        match self {
            Layer::Intensity => "intensity",
            Layer::MinDetectedHeight => "min_detected_height",
            Layer::MaxDetectedHeight => "max_detected_height",
            Layer::Observability => "observability",
            Layer::MinObservedHeight => "min_observed_height",
        }
    }

    /// Unit of the layer's values, for legends.
    pub const fn unit(self) -> &'static str {
        match self {
            Layer::Intensity => "remission",
            Layer::Observability => "rays",
            _ => "m",
        }
    }

    /// Value of a cell that received no data.
    pub const fn empty_value(self) -> f32 {
        match self {
            Layer::Observability => 0.0,
            _ => f32::NAN,
        }
    }

    /// Offset of this layer's plane in the layer buffer, in `f32` elements.
    pub const fn offset(self) -> usize {
        self as usize * CELLS
    }
}

/// Number of layers.
pub const LAYER_COUNT: usize = 5;
/// Length in `f32` elements of a buffer holding all layers: `LAYER_COUNT * CELLS`.
pub const LAYERS_LEN: usize = LAYER_COUNT * CELLS;

/// What one scan contributed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ScanStats {
    /// Points given.
    pub points: usize,
    /// Points with a finite position and intensity that fell inside the grid.
    pub used: usize,
    /// Points skipped because a coordinate or the intensity was not finite.
    pub skipped_non_finite: usize,
    /// Finite points outside the grid (their rays still count up to the grid border).
    pub outside_grid: usize,
}

/// A read-only view of the layers: `LAYER_COUNT` row-major `f32` planes of `CELLS` values.
#[derive(Clone, Copy, Debug)]
pub struct GridLayers<'a> {
    data: &'a [f32],
}

impl<'a> GridLayers<'a> {
    /// A view of no data (every lookup gives NaN).
    pub const EMPTY: GridLayers<'static> = GridLayers { data: &[] };

    /// Wraps a layer buffer; fails when it is shorter than [`LAYERS_LEN`].
    pub fn new(data: &'a [f32]) -> Result<Self, crate::Error> {
        match data.get(..LAYERS_LEN) {
            Some(data) => Ok(Self { data }),
            None => Err(crate::Error::BufferTooShort),
        }
    }

    /// All planes, `LAYERS_LEN` values in layer order.
    pub fn as_slice(&self) -> &'a [f32] {
        self.data
    }

    /// One plane of `CELLS` values.
    pub fn layer(&self, layer: Layer) -> &'a [f32] {
        self.data
            .get(layer.offset()..layer.offset() + CELLS)
            .unwrap_or(&[])
    }

    /// The value of `layer` at `cell`.
    pub fn get(&self, layer: Layer, cell: CellIndex) -> f32 {
        self.data
            .get(layer.offset().saturating_add(cell.linear()))
            .copied()
            .unwrap_or(f32::NAN)
    }
}
