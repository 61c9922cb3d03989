//! Waking on whichever comes first — a CAN frame, a camera frame or the next tick — so a
//! camera frame is decided on the moment it arrives instead of on the next 10 ms tick.
//!
//! Every event source that can be waited on exposes a file descriptor that is readable
//! while it has something to hand out: the SocketCAN socket, the camera's V4L2 device
//! or Unix socket, and for the in-process bus and camera (demo, soak, tests) a
//! [`Signal`] (an `eventfd`) that the producer raises and the consumer lowers once its
//! queue is empty. The runner waits on both with one `ppoll(2)` whose timeout is the
//! time left to the next tick (µs resolution, unlike `poll`'s ms).

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::time::Duration;

/// A level-triggered wake-up flag between threads of one process: readable (to
/// `poll`) from [`Signal::raise`] until [`Signal::lower`]. Raising an already raised
/// signal, or lowering a lowered one, is a no-op.
#[derive(Debug)]
pub struct Signal {
    fd: OwnedFd,
}

impl Signal {
    /// A lowered signal (an `eventfd` in non-blocking, close-on-exec mode).
    pub fn new() -> io::Result<Self> {
        // SAFETY: eventfd takes no pointers; a non-negative result is a new fd we own.
        let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `fd` was just returned by eventfd and is owned by nobody else.
        Ok(Self { fd: unsafe { OwnedFd::from_raw_fd(fd) } })
    }

    /// Makes the descriptor readable (wakes a waiter).
    pub fn raise(&self) {
        let one: u64 = 1;
        // SAFETY: writes 8 bytes from a live u64. The only failure of a non-blocking
        // eventfd write is EAGAIN on counter overflow, which still leaves it readable.
        let _ = unsafe { libc::write(self.fd.as_raw_fd(), (&one as *const u64).cast(), 8) };
    }

    /// Makes the descriptor unreadable again.
    pub fn lower(&self) {
        let mut v: u64 = 0;
        // SAFETY: reads at most 8 bytes into a live u64; EAGAIN (already lowered) is fine.
        let _ = unsafe { libc::read(self.fd.as_raw_fd(), (&mut v as *mut u64).cast(), 8) };
    }

    /// The descriptor to wait on.
    pub fn fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }
}

/// Waits until one of `fds` is readable (or reports an error or hang-up, which the
/// owner's next read turns into a typed error) or `timeout` passed. Returns which ones
/// are; all `false` on timeout or when a signal interrupted the wait.
pub fn wait_readable<const N: usize>(fds: [RawFd; N], timeout: Duration) -> io::Result<[bool; N]> {
    let mut pfds = fds.map(|fd| libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    });
    let ts = libc::timespec {
        tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `pfds` is a live array of N pollfds, `ts` a live timespec, no signal mask.
    let n = unsafe { libc::ppoll(pfds.as_mut_ptr(), N as libc::nfds_t, &ts, std::ptr::null()) };
    if n < 0 {
        let e = io::Error::last_os_error();
        return if e.kind() == io::ErrorKind::Interrupted { Ok([false; N]) } else { Err(e) };
    }
    let ready = libc::POLLIN | libc::POLLERR | libc::POLLHUP | libc::POLLNVAL;
    Ok(pfds.map(|p| p.revents & ready != 0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn a_raised_signal_wakes_a_waiter_and_lowering_it_rearms() {
        let a = Signal::new().unwrap();
        let b = Signal::new().unwrap();
        assert_eq!(wait_readable([a.fd(), b.fd()], Duration::ZERO).unwrap(), [false, false]);
        b.raise();
        b.raise();
        assert_eq!(wait_readable([a.fd(), b.fd()], Duration::ZERO).unwrap(), [false, true]);
        b.lower();
        assert_eq!(wait_readable([a.fd(), b.fd()], Duration::ZERO).unwrap(), [false, false]);
        b.lower();
        assert_eq!(wait_readable([a.fd(), b.fd()], Duration::ZERO).unwrap(), [false, false]);
    }

    #[test]
    fn a_signal_raised_by_another_thread_ends_the_wait_early() {
        let s = std::sync::Arc::new(Signal::new().unwrap());
        let t = {
            let s = s.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(20));
                s.raise();
            })
        };
        let t0 = Instant::now();
        let r = wait_readable([s.fd()], Duration::from_secs(30)).unwrap();
        t.join().unwrap();
        assert_eq!(r, [true]);
        // Woken by the raise, not by the 30 s timeout.
        assert!(t0.elapsed() < Duration::from_secs(20), "{:?}", t0.elapsed());
    }
}
