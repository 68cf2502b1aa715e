//! The commands beyond a plain run, one module per job: [`mod@sweep`] (parameter sweeps on the
//! cached packing; its table and plots in [`sweep_report`]; in parts in [`sweep_parts`]; as
//! Slurm jobs in [`slurm`], their status in [`slurm_status`]), [`mod@penetrate`] (penetration
//! of an external packing), [`mod@smp`] (SMP analysis of `.pnt` or simulated CSV files) and
//! [`mod@study`] (speed against error over an ensemble, run as sweep variants; its outputs in
//! [`study_report`]). The
//! parallel runner the batches share is [`run_parallel`].

use anyhow::{Context, Result};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

pub mod penetrate;
pub mod slurm;
pub mod slurm_status;
pub mod smp;
pub mod study;
pub mod study_report;
pub mod sweep;
pub mod sweep_parts;
pub mod sweep_report;

pub use penetrate::penetrate;
pub use smp::{expand_smp_inputs, smp, smp_output_names};
pub use study::{
    load_study, study, study_layout, study_part, study_plan, study_shared, StudyOptions,
    StudyPartLine, StudySummary,
};
pub use study_report::format_study;
pub use sweep::{
    expand_sweep, sweep, SweepOptions, SweepRow, SweepSummary, VariantStatus, MAX_SWEEP_VARIANTS,
};
pub use sweep_parts::{
    format_sweep_plan, parse_part, sweep_collect, sweep_layout, sweep_part, sweep_plan,
    SweepLayout, SweepPart, SweepPlanLine, TaskRecord,
};
pub use sweep_report::{format_sweep, sweep_csv};

/// Runs `f(0..n)` on `jobs` worker threads, each with its own rayon pool of `threads` threads
/// (so that whatever `f` runs in parallel stays within its share of the cores). Results come
/// back in index order; a panic in `f` becomes that index's error.
pub fn run_parallel<T: Send>(
    n: usize,
    jobs: usize,
    threads: usize,
    f: impl Fn(usize) -> Result<T> + Sync,
) -> Result<Vec<Result<T>>> {
    let slots: Vec<Mutex<Option<Result<T>>>> = (0..n).map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let pools = (0..jobs.clamp(1, n.max(1)))
        .map(|w| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads.max(1))
                .thread_name(move |t| format!("sweep-{w}-{t}"))
                .build()
                .context("cannot start a thread pool for the sweep")
        })
        .collect::<Result<Vec<_>>>()?;
    std::thread::scope(|scope| {
        for pool in &pools {
            let (slots, next, f) = (&slots, &next, &f);
            scope.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= n {
                    break;
                }
                let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    pool.install(|| f(i))
                }))
                .unwrap_or_else(|p| {
                    let msg = p
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_else(|| "unknown panic".into());
                    Err(anyhow::anyhow!("internal error (panic): {msg}"))
                });
                *slots[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
            });
        }
    });
    Ok(slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .unwrap_or_else(|p| p.into_inner())
                .unwrap_or_else(|| Err(anyhow::anyhow!("not run")))
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::bail;

    #[test]
    fn run_parallel_keeps_order_isolates_failures_and_sizes_pools() {
        let r = run_parallel(6, 2, 1, |i| {
            if i == 2 {
                bail!("bad variant {i}");
            }
            if i == 4 {
                panic!("boom in {i}");
            }
            Ok((i, rayon::current_num_threads()))
        })
        .unwrap();
        assert_eq!(r.len(), 6);
        for (i, x) in r.iter().enumerate() {
            match i {
                2 => assert!(format!("{:#}", x.as_ref().unwrap_err()).contains("bad variant 2")),
                4 => {
                    let e = format!("{:#}", x.as_ref().unwrap_err());
                    assert!(e.contains("panic") && e.contains("boom in 4"), "{e}");
                }
                _ => assert_eq!(x.as_ref().unwrap(), &(i, 1), "slot {i}"),
            }
        }
        // Each job's work sees its own pool of the requested size.
        let r = run_parallel(3, 1, 2, |_| Ok(rayon::current_num_threads())).unwrap();
        assert!(r.iter().all(|x| *x.as_ref().unwrap() == 2));
    }
}
