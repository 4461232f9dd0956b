//! The threads of `gridcore_mapper_compute_parallel`: scoped, started for the call.

use crate::boundary::lock;
use std::sync::Mutex;

/// Runs each phase's tasks on up to `threads` scoped threads (the calling one among them),
/// each taking the next task not yet taken.
pub(crate) struct ScopedThreads {
    pub(crate) threads: usize,
}

impl gridcore::Parallel for ScopedThreads {
    fn run_tasks<T: gridcore::Task>(&self, tasks: &mut [T]) {
        let helpers = self.threads.min(tasks.len()).saturating_sub(1);
        let queue = Mutex::new(tasks.iter_mut());
        let work = || loop {
            let next = lock(&queue).next();
            match next {
                Some(t) => t.run(),
                None => break,
            }
        };
        std::thread::scope(|s| {
            for _ in 0..helpers {
                s.spawn(work);
            }
            work();
        });
    }
}
