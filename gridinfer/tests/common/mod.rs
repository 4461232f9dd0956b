//! What the tests share: segmenter options whose ONNX Runtime is `ORT_DYLIB_PATH` where set,
//! else the library fetched (once per machine) into the cache the semgrid CLI uses.

use gridinfer::SegmenterOptions;

/// Default options with a loadable ONNX Runtime.
pub fn options() -> SegmenterOptions {
    if std::env::var_os("ORT_DYLIB_PATH").is_some_and(|p| !p.is_empty()) {
        return SegmenterOptions::default();
    }
    let cache = gridinfer::runtime::default_cache_dir()
        .expect("neither SEMGRID_ORT_CACHE, XDG_CACHE_HOME nor HOME is set");
    let library = gridinfer::runtime::fetch(&cache)
        .unwrap_or_else(|e| panic!("fetching ONNX Runtime into {}: {e}", cache.display()));
    SegmenterOptions::default().with_runtime_library(library)
}
