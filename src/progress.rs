//! How long work reports its progress: one trait for dataset generation, prediction, the whole
//! chain and simulation, so that the library prints nothing itself. The CLI shows progress
//! bars ([`Bars`]); tests and embedders pass [`Quiet`] or their own.

use indicatif::{ProgressBar, ProgressStyle};
use std::sync::Mutex;

/// Receives the progress of long work: [`Progress::start`] once per stage, then
/// [`Progress::step`] once per item done (from any thread), then [`Progress::finish`].
pub trait Progress: Sync {
    /// A stage of `total` items, named `what` (e.g. "scans", "grids"), starts.
    fn start(&self, what: &str, total: u64);
    /// One item of the current stage is done.
    fn step(&self);
    /// The current stage ended.
    fn finish(&self);
}

/// Reports nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct Quiet;

impl Progress for Quiet {
    fn start(&self, _: &str, _: u64) {}
    fn step(&self) {}
    fn finish(&self) {}
}

/// A progress bar on the terminal per stage (indicatif; hidden where stderr is no terminal).
#[derive(Debug, Default)]
pub struct Bars {
    bar: Mutex<Option<ProgressBar>>,
}

impl Bars {
    /// Bars, none shown yet.
    pub fn new() -> Self {
        Self::default()
    }

    fn current(&self) -> Option<ProgressBar> {
        self.bar.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }
}

impl Progress for Bars {
    fn start(&self, what: &str, total: u64) {
        let pb = ProgressBar::new(total);
        pb.set_style(
            ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} ({eta} left)")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        pb.set_message(what.to_string());
        if let Some(old) = self
            .bar
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .replace(pb)
        {
            old.finish_and_clear();
        }
    }

    fn step(&self) {
        if let Some(pb) = self.current() {
            pb.inc(1);
        }
    }

    fn finish(&self) {
        if let Some(pb) = self.bar.lock().unwrap_or_else(|e| e.into_inner()).take() {
            pb.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU64, Ordering};

    /// Counts what it is told.
    #[derive(Default)]
    struct Count {
        started: AtomicU64,
        steps: AtomicU64,
        finished: AtomicU64,
    }

    impl Progress for Count {
        fn start(&self, _: &str, total: u64) {
            self.started.fetch_add(total, Ordering::Relaxed);
        }
        fn step(&self) {
            self.steps.fetch_add(1, Ordering::Relaxed);
        }
        fn finish(&self) {
            self.finished.fetch_add(1, Ordering::Relaxed);
        }
    }

    #[test]
    fn simulation_reports_one_step_per_scan() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = crate::simulate::SimConfig {
            scans: 3,
            ..Default::default()
        };
        let count = Count::default();
        crate::simulate::simulate(dir.path(), &cfg, &count).unwrap();
        assert_eq!(count.started.load(Ordering::Relaxed), 3);
        assert_eq!(count.steps.load(Ordering::Relaxed), 3);
        assert_eq!(count.finished.load(Ordering::Relaxed), 1);
    }

    #[test]
    fn bars_take_steps_from_several_threads() {
        let bars = Bars::new();
        bars.start("items", 100);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| (0..25).for_each(|_| bars.step()));
            }
        });
        assert_eq!(bars.current().map(|pb| pb.position()), Some(100));
        bars.finish();
        assert!(bars.current().is_none());
    }
}
