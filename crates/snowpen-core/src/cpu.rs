//! CPU time of the calling thread: the cost of a computation that is much less sensitive to
//! the machine's load than its wall time.

/// CPU time (user + system) the calling thread has used so far [s], from the thread CPU clock;
/// `None` where there is none.
pub fn thread_cpu_time_s() -> Option<f64> {
    #[cfg(unix)]
    {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime writes one timespec into the struct we own.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        (rc == 0).then_some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9)
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// CPU time [s] used so far by the threads of the current rayon pool, plus the calling thread
/// when it is not one of them (a plain run: the main thread and the global pool). A sweep's
/// variant runs in a pool of its own, so this counts its work alone. `None` where there is no
/// thread CPU clock.
pub fn pool_cpu_time_s() -> Option<f64> {
    let own = if rayon::current_thread_index().is_none() {
        thread_cpu_time_s()?
    } else {
        0.0
    };
    let pool: Vec<Option<f64>> = rayon::broadcast(|_| thread_cpu_time_s());
    pool.into_iter().sum::<Option<f64>>().map(|p| p + own)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thread_cpu_time_counts_this_threads_work_and_not_sleep() {
        let t0 = thread_cpu_time_s().expect("a thread CPU clock on this platform");
        let w0 = std::time::Instant::now();
        // Busy work: at least 50 ms of wall time on this thread.
        let mut x = 0u64;
        while w0.elapsed().as_secs_f64() < 0.05 {
            for i in 0..10_000u64 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
            }
        }
        std::hint::black_box(x);
        let busy = thread_cpu_time_s().unwrap() - t0;
        let wall = w0.elapsed().as_secs_f64();
        assert!(
            busy > 0.0 && busy <= wall + 0.01,
            "cpu {busy} s, wall {wall} s"
        );
        // Sleeping uses no CPU.
        let t1 = thread_cpu_time_s().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(100));
        let slept = thread_cpu_time_s().unwrap() - t1;
        assert!(slept < 0.05, "{slept} s of CPU while sleeping 0.1 s");
    }
}
