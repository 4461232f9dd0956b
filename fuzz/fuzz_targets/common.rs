//! Shared by the fuzz targets (included with `#[macro_use] #[path = "common.rs"] mod common`).

/// True for the first time this call site runs in the process and every `every`-th time after:
/// the work that touches whole grids (a polar remap, copying or encoding all 501 x 1001 cells)
/// runs that often, so that most inputs run at full speed. Picked by a counter per call site
/// and not by an input byte, because the fuzzer keeps the inputs that reach new code, and with
/// them whatever byte chose the slow path. Rerunning one input (`cargo fuzz run TARGET FILE`,
/// how a crash is reproduced) makes it the first, so it takes every path.
macro_rules! now_and_then {
    ($every:expr) => {{
        static RUNS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed) % $every == 0
    }};
}
