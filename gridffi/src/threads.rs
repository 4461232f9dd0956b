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
                Some(t) => run_task(t),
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

/// `task.run()`, or its AVX2 copy (`gridcore::Task::avx2`, the same bits) where
/// `gridcore::isa::avx2_available`.
fn run_task<T: gridcore::Task>(task: &mut T) {
    #[cfg(target_arch = "x86_64")]
    if let Some(run) = task.avx2().filter(|_| gridcore::isa::avx2_available()) {
        // SAFETY: the CPU has every target feature of the copy (detected at run time).
        return unsafe { run(task) };
    }
    task.run()
}
