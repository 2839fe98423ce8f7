//! A stop asked for from outside the process: SIGINT (Ctrl-C) or SIGTERM. `pegctl run`
//! installs the handler ([`install`]); the trial in progress then ends at its next cycle
//! with the robot sent its stop and the trial log finished
//! ([`super::StopReason::Interrupted`]), no further trial or retract starts, and the
//! process exits with `128 +` the signal's number, as a shell reports a signalled
//! command. A second signal while that is under way ends the process at once.
//!
//! The request is process-wide, as a signal is: nothing sets it unless [`install`] was
//! called, so the virtual cell's parallel trials never see it.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, LazyLock};

use signal_hook::consts::{SIGINT, SIGTERM};

/// The signal received, or 0.
static RECEIVED: LazyLock<Arc<AtomicUsize>> = LazyLock::new(Arc::default);
/// Set by the first signal: arms the immediate exit on the second.
static ARMED: LazyLock<Arc<AtomicBool>> = LazyLock::new(Arc::default);

/// The signal that asked for the stop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Interrupt {
    signal: i32,
}

impl Interrupt {
    /// The signal's number.
    pub fn signal(&self) -> i32 {
        self.signal
    }

    /// The process's exit status for it: 128 + the signal's number (130 for SIGINT,
    /// 143 for SIGTERM).
    pub fn exit_status(&self) -> u8 {
        u8::try_from(128 + self.signal).unwrap_or(u8::MAX)
    }
}

impl core::fmt::Display for Interrupt {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.signal {
            SIGINT => write!(f, "SIGINT"),
            SIGTERM => write!(f, "SIGTERM"),
            n => write!(f, "signal {n}"),
        }
    }
}

/// Installs the handler for SIGINT and SIGTERM: the first records the request, a second
/// exits at once with its status.
pub fn install() -> std::io::Result<()> {
    for signal in [SIGINT, SIGTERM] {
        // The exit must be registered first: it acts on the second signal only.
        signal_hook::flag::register_conditional_shutdown(signal, 128 + signal, ARMED.clone())?;
        signal_hook::flag::register(signal, ARMED.clone())?;
        let number = usize::try_from(signal).unwrap_or(usize::MAX);
        signal_hook::flag::register_usize(signal, RECEIVED.clone(), number)?;
    }
    Ok(())
}

/// The stop asked for, if one has been.
pub fn requested() -> Option<Interrupt> {
    match RECEIVED.load(Ordering::SeqCst) {
        0 => None,
        n => Some(Interrupt {
            signal: i32::try_from(n).unwrap_or(i32::MAX),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_exit_status_is_128_plus_the_signal() {
        let int = Interrupt { signal: SIGINT };
        assert_eq!(
            (int.exit_status(), int.to_string().as_str()),
            (130, "SIGINT")
        );
        let term = Interrupt { signal: SIGTERM };
        assert_eq!(
            (term.exit_status(), term.to_string().as_str()),
            (143, "SIGTERM")
        );
    }
}
