//! The measuring thread's CPU time, shared by the benches that time rows by it
//! (benches/study_mix.rs, benches/metric_passes.rs).

/// This thread's time on a CPU (ns), from clock_gettime(CLOCK_THREAD_CPUTIME_ID)
/// (Linux): on a shared machine the time other processes hold the core
/// does not count against the row. (/proc/thread-self/schedstat would be
/// stale by up to a scheduler tick, 4 ms: 6 % of a row.)
#[cfg(target_os = "linux")]
pub fn thread_cpu_ns() -> Option<u64> {
    #[repr(C)]
    struct Timespec {
        tv_sec: i64,
        tv_nsec: i64,
    }
    extern "C" {
        fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
    }
    const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
    let mut ts = Timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid pointer to a timespec; glibc's clock_gettime.
    let rc = unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    (rc == 0).then(|| ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64)
}

#[cfg(not(target_os = "linux"))]
pub fn thread_cpu_ns() -> Option<u64> {
    None
}
