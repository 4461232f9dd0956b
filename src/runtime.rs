//! ONNX Runtime for the command line: `ORT_DYLIB_PATH` where set, else the library that
//! gridinfer's `fetch` puts into semgrid's machine-level cache on first use (said on screen,
//! once). gridinfer itself never fetches; this is where the CLI (and the project's tests) get
//! the library from.

use anyhow::{Context, Result};
use gridinfer::runtime::{default_cache_dir, fetch, LIBRARY_FILE, ORT_VERSION};
use gridinfer::SegmenterOptions;
use std::path::PathBuf;

/// The ONNX Runtime library the CLI uses: `ORT_DYLIB_PATH` when set (checked by gridinfer when
/// it loads), else `LIBRARY_FILE` in [`default_cache_dir`], fetched there first when missing.
pub fn library() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(p));
    }
    let cache = default_cache_dir().context(
        "no folder for ONNX Runtime: set SEMGRID_ORT_CACHE (or HOME), or ORT_DYLIB_PATH",
    )?;
    if !cache.join(LIBRARY_FILE).is_file() {
        eprintln!(
            "semgrid: fetching ONNX Runtime {ORT_VERSION} (the onnxruntime wheel from PyPI, ~24 MB) into {} with pip; once, later runs reuse it (set ORT_DYLIB_PATH to use your own)",
            cache.display()
        );
    }
    Ok(fetch(&cache)?)
}

/// Segmenter options that load [`library`].
pub fn segmenter_options() -> Result<SegmenterOptions> {
    Ok(SegmenterOptions::default().with_runtime_library(library()?))
}
