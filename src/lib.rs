//! semgrid: the command-line side of the stack. File formats, owned mappers, renderings and
//! the synthetic SemanticKITTI generator; the grid computation itself lives in `gridcore`.

pub mod accuracy;
pub mod dataset;
pub mod eval;
pub mod groundtruth;
pub mod io;
pub mod kitti;
pub mod labelconfig;
pub mod mapper;
#[cfg(feature = "infer")]
pub mod pipeline;
#[cfg(feature = "infer")]
pub mod predict;
pub mod progress;
pub mod render;
pub mod report;
#[cfg(feature = "infer")]
pub mod runtime;
pub mod simulate;
