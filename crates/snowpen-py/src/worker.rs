//! Running a long stage call from Python: the computation runs on a worker thread without the
//! GIL while the calling thread waits, draws progress with tqdm (if installed) and watches for
//! Ctrl-C.
//!
//! Ctrl-C: Python's handler only sets a flag; the waiting thread sees it (`check_signals`), sets
//! the cancel flag, and the computation stops at its next progress report (the start of a phase
//! or a progress tick) by unwinding with a private payload; the call then raises
//! `KeyboardInterrupt`. Stage crates own all their data, so unwinding frees it; the cache commits
//! by rename inside code that reports no progress, so an interrupted `run` leaves no corrupt
//! cache entry (a stage's scratch directory is cleaned, or for the DEM resumed, on the next run).

use pyo3::prelude::*;
use snowpen_core::Progress;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// The unwinding payload of a cancelled computation.
struct Cancelled;

/// Progress shared between the worker (writes) and the waiting thread (reads).
#[derive(Default)]
pub struct SharedProgress {
    phase: Mutex<(String, u64)>,
    generation: AtomicU64,
    done: AtomicU64,
    cancel: AtomicBool,
}

impl SharedProgress {
    fn stop_if_cancelled(&self) {
        if self.cancel.load(Ordering::Relaxed) {
            resume_unwind(Box::new(Cancelled));
        }
    }
}

impl Progress for SharedProgress {
    fn begin(&self, stage: &str, total: u64) {
        self.stop_if_cancelled();
        let mut p = self.phase.lock().unwrap_or_else(|e| e.into_inner());
        *p = (stage.to_string(), total);
        self.done.store(0, Ordering::Relaxed);
        self.generation.fetch_add(1, Ordering::Release);
    }

    fn advance(&self, n: u64) {
        self.stop_if_cancelled();
        self.done.fetch_add(n, Ordering::Relaxed);
    }
}

/// A tqdm bar for the current phase (none if tqdm is missing or progress is off).
struct Bar<'py> {
    tqdm: Option<Bound<'py, PyAny>>,
    bar: Option<Bound<'py, PyAny>>,
    generation: u64,
    shown: u64,
}

impl<'py> Bar<'py> {
    fn new(py: Python<'py>, show: bool) -> Self {
        let tqdm = show
            .then(|| {
                py.import("tqdm.auto")
                    .or_else(|_| py.import("tqdm"))
                    .and_then(|m| m.getattr("tqdm"))
                    .ok()
            })
            .flatten();
        Self {
            tqdm,
            bar: None,
            generation: 0,
            shown: 0,
        }
    }

    /// Brings the bar up to date; a failing tqdm call switches progress off (never an error).
    fn update(&mut self, p: &SharedProgress) {
        let Some(tqdm) = self.tqdm.clone() else {
            return;
        };
        let generation = p.generation.load(Ordering::Acquire);
        if generation != self.generation {
            self.close();
            self.generation = generation;
            self.shown = 0;
            let (name, total) = p.phase.lock().unwrap_or_else(|e| e.into_inner()).clone();
            let py = tqdm.py();
            let kwargs = pyo3::types::PyDict::new(py);
            let total: Option<u64> = (total > 0).then_some(total);
            let made = kwargs
                .set_item("total", total)
                .and_then(|_| kwargs.set_item("desc", name))
                .and_then(|_| kwargs.set_item("leave", false))
                .and_then(|_| tqdm.call((), Some(&kwargs)));
            match made {
                Ok(b) => self.bar = Some(b),
                Err(_) => self.tqdm = None,
            }
        }
        if let Some(b) = &self.bar {
            let n = p.done.load(Ordering::Relaxed);
            if n > self.shown {
                let step = n - self.shown;
                self.shown = n;
                if b.call_method1("update", (step,)).is_err() {
                    self.tqdm = None;
                }
            }
        }
    }

    fn close(&mut self) {
        if let Some(b) = self.bar.take() {
            let _ = b.call_method0("close");
        }
    }
}

/// Runs `f` on a worker thread without the GIL (see the module docs). `show`: draw progress.
/// Errors of `f` become `SnowpenError`; Ctrl-C gives `KeyboardInterrupt`; a panic gives
/// `SnowpenError` naming it as an internal error.
pub fn interruptible<R, F>(py: Python<'_>, show: bool, f: F) -> PyResult<R>
where
    R: Send,
    F: FnOnce(Arc<SharedProgress>) -> anyhow::Result<R> + Send,
{
    let progress = Arc::new(SharedProgress::default());
    let finished = (Mutex::new(false), Condvar::new());
    let mut bar = Bar::new(py, show);
    let mut interrupt: Option<PyErr> = None;
    let outcome = std::thread::scope(|s| {
        let worker_progress = Arc::clone(&progress);
        let finished = &finished;
        let handle = s.spawn(move || {
            let r = catch_unwind(AssertUnwindSafe(|| f(worker_progress)));
            *finished.0.lock().unwrap_or_else(|e| e.into_inner()) = true;
            finished.1.notify_all();
            r
        });
        loop {
            let done = py.detach(|| {
                let guard = finished.0.lock().unwrap_or_else(|e| e.into_inner());
                let (guard, _) = finished
                    .1
                    .wait_timeout_while(guard, Duration::from_millis(100), |d| !*d)
                    .unwrap_or_else(|e| e.into_inner());
                *guard
            });
            if done {
                break;
            }
            if let Err(e) = py.check_signals() {
                progress.cancel.store(true, Ordering::Relaxed);
                interrupt = Some(e);
                break;
            }
            bar.update(&progress);
        }
        py.detach(|| handle.join())
    });
    bar.close();
    let outcome = outcome.unwrap_or_else(Err);
    match outcome {
        Ok(Ok(r)) => match interrupt {
            // The computation finished before it saw the cancel flag: still honour Ctrl-C.
            Some(e) => Err(e),
            None => Ok(r),
        },
        Ok(Err(e)) => Err(interrupt.unwrap_or_else(|| crate::errors::snowpen_error(&e))),
        Err(payload) if payload.is::<Cancelled>() => Err(interrupt
            .unwrap_or_else(|| pyo3::exceptions::PyKeyboardInterrupt::new_err("interrupted"))),
        Err(payload) => {
            let msg = payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(crate::errors::SnowpenError::new_err(format!(
                "internal error (a Rust panic; please report it): {msg}"
            )))
        }
    }
}
