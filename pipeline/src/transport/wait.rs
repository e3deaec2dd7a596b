//! Event-driven wait over the listeners of several inputs (epoll).
//!
//! iceoryx2's WaitSet collects its wake-ups into a fresh Vec on every wait;
//! this waiter uses a fixed array, so the per-sample path allocates nothing.

/// What [`Waiter::wait`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitOutcome {
    /// At least one input has events; bit i = input i.
    Ready(u32),
    Timeout,
    /// A signal interrupted the wait (check `stop_requested`).
    Interrupted,
}

/// An epoll set of listener file descriptors.
pub struct Waiter {
    epfd: i32,
}

const MAX_EVENTS: usize = 8;

impl Waiter {
    /// Watches `fds` (input i reports as bit i).
    pub fn new(fds: &[i32]) -> std::io::Result<Self> {
        // SAFETY: plain syscalls on descriptors we own or were handed.
        let epfd = unsafe { libc::epoll_create1(libc::EPOLL_CLOEXEC) };
        if epfd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let w = Self { epfd };
        for (i, fd) in fds.iter().enumerate() {
            let mut ev = libc::epoll_event {
                events: libc::EPOLLIN as u32,
                u64: i as u64,
            };
            // SAFETY: `ev` lives across the call; epfd is ours.
            if unsafe { libc::epoll_ctl(epfd, libc::EPOLL_CTL_ADD, *fd, &mut ev) } < 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
        Ok(w)
    }

    /// Sleeps until an input has events or `timeout_ms` passes (-1 = forever).
    pub fn wait(&self, timeout_ms: i32) -> WaitOutcome {
        let mut evs = [libc::epoll_event { events: 0, u64: 0 }; MAX_EVENTS];
        // SAFETY: `evs` has room for MAX_EVENTS entries.
        let n =
            unsafe { libc::epoll_wait(self.epfd, evs.as_mut_ptr(), MAX_EVENTS as i32, timeout_ms) };
        if n < 0 {
            return WaitOutcome::Interrupted;
        }
        if n == 0 {
            return WaitOutcome::Timeout;
        }
        let mut mask = 0u32;
        for e in &evs[..n as usize] {
            mask |= 1 << (e.u64 as u32 & 31);
        }
        WaitOutcome::Ready(mask)
    }
}

impl Drop for Waiter {
    fn drop(&mut self) {
        // SAFETY: closing our own epoll descriptor once.
        unsafe { libc::close(self.epfd) };
    }
}

/// Milliseconds from `now_ns` until `deadline_ns`, for [`Waiter::wait`]
/// (rounded up so a wake-up is never early; 0 when past).
pub fn ms_until(now_ns: u64, deadline_ns: u64) -> i32 {
    if deadline_ns <= now_ns {
        0
    } else {
        (deadline_ns - now_ns)
            .div_ceil(1_000_000)
            .min(i32::MAX as u64) as i32
    }
}
