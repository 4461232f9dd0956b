//! ONNX Runtime for the command line (placeholder while the CLI moves; replaced next).

use anyhow::Result;
use gridinfer::SegmenterOptions;

/// Segmenter options with ONNX Runtime found.
pub fn segmenter_options() -> Result<SegmenterOptions> {
    Ok(SegmenterOptions::default())
}
