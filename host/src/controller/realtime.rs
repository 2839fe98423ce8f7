//! Real-time scheduling for the cell PC's two loops: the control loop (the thread that
//! runs the trials) and the sensor poller, each under `SCHED_FIFO` (the poller one
//! priority above, so a sample is never held behind a control cycle), optionally pinned
//! to a CPU, with the process's memory locked (`mlockall`) so no page fault stalls a
//! cycle. Without the privilege (`CAP_SYS_NICE`, an `rtprio` limit) the calls fail
//! with `EPERM`: `pegctl run` then warns and runs at normal priority.

use std::io;

/// `[realtime]` as the controller takes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RealtimeSettings {
    /// `SCHED_FIFO` priority of the control loop (1–98; the poller takes one more);
    /// 0: normal scheduling.
    pub priority: i32,
    /// Lock the process's memory.
    pub lock_memory: bool,
    /// Pin the control loop to this CPU.
    pub control_cpu: Option<usize>,
    /// Pin the poller to this CPU.
    pub poller_cpu: Option<usize>,
}

impl Default for RealtimeSettings {
    /// Priority 80 (poller 81): above the kernel's threaded interrupts at 50, below
    /// the watchdog and migration threads at 99; memory locked; no pinning.
    fn default() -> Self {
        Self {
            priority: 80,
            lock_memory: true,
            control_cpu: None,
            poller_cpu: None,
        }
    }
}

/// Why a thread could not be made real-time.
#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    /// The priority is outside `SCHED_FIFO`'s range.
    #[error("priority {0} is outside SCHED_FIFO's 1–99")]
    Priority(i32),
    /// The process may not do it (`EPERM`).
    #[error(
        "{what}: not permitted ({source}); give pegctl CAP_SYS_NICE and CAP_IPC_LOCK, or an rtprio and memlock limit"
    )]
    NotPermitted {
        /// What was refused.
        what: &'static str,
        /// The OS error.
        #[source]
        source: io::Error,
    },
    /// Any other failure (e.g. a CPU that does not exist).
    #[error("{what}: {source}")]
    Os {
        /// What failed.
        what: &'static str,
        /// The OS error.
        #[source]
        source: io::Error,
    },
}

fn os_error(what: &'static str, code: i32) -> RealtimeError {
    let source = io::Error::from_raw_os_error(code);
    if code == libc::EPERM {
        RealtimeError::NotPermitted { what, source }
    } else {
        RealtimeError::Os { what, source }
    }
}

/// Puts `thread` under `SCHED_FIFO` at `priority`, pinned to `cpu` if given.
pub fn make_realtime(
    thread: libc::pthread_t,
    priority: i32,
    cpu: Option<usize>,
) -> Result<(), RealtimeError> {
    if !(1..=99).contains(&priority) {
        return Err(RealtimeError::Priority(priority));
    }
    if let Some(cpu) = cpu {
        pin(thread, cpu)?;
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `thread` is a live thread's handle (the caller's own or a joinable one it
    // holds); `param` outlives the call.
    let code = unsafe { libc::pthread_setschedparam(thread, libc::SCHED_FIFO, &param) };
    if code != 0 {
        return Err(os_error("SCHED_FIFO", code));
    }
    Ok(())
}

/// Keeps `thread` (and the threads it starts after) on `cpu`.
pub fn pin(thread: libc::pthread_t, cpu: usize) -> Result<(), RealtimeError> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(os_error("CPU affinity", libc::EINVAL));
    }
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes inside it (cpu is
    // below CPU_SETSIZE); the call reads `size_of` bytes of it.
    let code = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::pthread_setaffinity_np(thread, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if code != 0 {
        return Err(os_error("CPU affinity", code));
    }
    Ok(())
}

/// Puts `thread` back under normal scheduling (`SCHED_OTHER`).
pub fn make_normal(thread: libc::pthread_t) -> Result<(), RealtimeError> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: as in `make_realtime`.
    let code = unsafe { libc::pthread_setschedparam(thread, libc::SCHED_OTHER, &param) };
    if code != 0 {
        return Err(os_error("SCHED_OTHER", code));
    }
    Ok(())
}

/// `thread`'s scheduling policy and priority.
pub fn scheduling(thread: libc::pthread_t) -> io::Result<(i32, i32)> {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: as in `make_realtime`; both out-pointers are live locals.
    let code = unsafe { libc::pthread_getschedparam(thread, &mut policy, &mut param) };
    if code != 0 {
        return Err(io::Error::from_raw_os_error(code));
    }
    Ok((policy, param.sched_priority))
}

/// The calling thread's handle.
pub fn this_thread() -> libc::pthread_t {
    // SAFETY: always valid for the calling thread.
    unsafe { libc::pthread_self() }
}

/// Locks the process's present and future pages in memory.
pub fn lock_memory() -> Result<(), RealtimeError> {
    // SAFETY: no pointers; the flags are the two documented ones.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        let code = io::Error::last_os_error()
            .raw_os_error()
            .unwrap_or(libc::EIO);
        return Err(os_error("mlockall", code));
    }
    Ok(())
}

/// Applies `settings` to the calling thread (the control loop) and `poller`: each step
/// that fails is a warning, not a stop (the run goes on at normal priority). Returns
/// one line per step.
pub fn apply(settings: &RealtimeSettings, poller: Option<libc::pthread_t>) -> Vec<String> {
    if settings.priority == 0 {
        return vec!["realtime: off (priority 0): normal scheduling".into()];
    }
    let mut lines = Vec::new();
    let mut step = |what: &str, result: Result<(), RealtimeError>| {
        lines.push(match result {
            Ok(()) => format!("realtime: {what}"),
            Err(e) => format!("WARNING: realtime: {what} failed: {e}; running without it"),
        });
    };
    let p = settings.priority;
    step(
        &format!("control loop SCHED_FIFO {p}"),
        make_realtime(this_thread(), p, settings.control_cpu),
    );
    if let Some(poller) = poller {
        step(
            &format!("sensor poller SCHED_FIFO {}", p + 1),
            make_realtime(poller, p + 1, settings.poller_cpu),
        );
    }
    if settings.lock_memory {
        step("memory locked", lock_memory());
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_becomes_fifo_or_the_refusal_is_typed() {
        // A thread of its own: the test harness's must not change.
        let outcome = std::thread::spawn(|| {
            let me = this_thread();
            let result = make_realtime(me, 10, Some(0));
            (result, scheduling(me).expect("readable"))
        })
        .join()
        .expect("the thread ran");
        match outcome {
            (Ok(()), (policy, priority)) => {
                assert_eq!((policy, priority), (libc::SCHED_FIFO, 10));
            }
            (Err(RealtimeError::NotPermitted { .. }), (policy, _)) => {
                assert_eq!(policy, libc::SCHED_OTHER);
            }
            (Err(e), _) => panic!("unexpected: {e}"),
        }
    }

    #[test]
    fn bad_settings_are_typed_errors_and_priority_zero_is_off() {
        let me = this_thread();
        assert!(matches!(
            make_realtime(me, 0, None),
            Err(RealtimeError::Priority(0))
        ));
        assert!(matches!(
            make_realtime(me, 100, None),
            Err(RealtimeError::Priority(100))
        ));
        assert!(matches!(
            make_realtime(me, 10, Some(1 << 20)),
            Err(RealtimeError::Os { .. })
        ));
        let off = RealtimeSettings {
            priority: 0,
            ..RealtimeSettings::default()
        };
        assert_eq!(
            apply(&off, None),
            vec!["realtime: off (priority 0): normal scheduling"]
        );
        assert_eq!(scheduling(me).expect("readable").0, libc::SCHED_OTHER);
    }
}
