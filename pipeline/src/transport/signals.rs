//! SIGINT / SIGTERM / SIGHUP → a flag every loop checks (async-signal-safe).
//! SIGHUP (the terminal closed) stops in the same order: its default would
//! kill the process mid-write, cutting a recorder's files mid-line.
//!
//! The handler is installed without SA_RESTART, so a blocking wait
//! (epoll, clock_nanosleep, waitpid) returns EINTR and the loop sees the flag.

use std::sync::atomic::{AtomicBool, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_sig: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Installs the handler for SIGINT, SIGTERM and SIGHUP (idempotent).
pub fn install_stop_handlers() {
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        // SAFETY: a zeroed sigaction with a plain handler is valid; the
        // handler only stores to an atomic.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = 0;
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}

pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// Requests the same orderly stop a signal would (threads of `run`, tests).
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}
