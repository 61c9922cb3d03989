//! A CAN bus inside one process: every [`BusEndpoint`] is one node on a broadcast bus.
//! A frame sent by one endpoint is queued at every *other* endpoint (SocketCAN's
//! default: no echo of one's own frames). Queues are bounded and allocated at creation,
//! so sending and receiving never allocate; a full receive queue drops the frame and
//! counts it, as a kernel socket buffer would.
//!
//! Fault injection for tests: [`InProcessBus::inject_bus_error`] delivers an error event
//! to every endpoint, [`BusEndpoint::set_tx_fault`] makes an endpoint's `send` fail with
//! `ENOBUFS` as a saturated SocketCAN queue does, [`BusEndpoint::set_rx_fault`] its `recv`
//! with `ENETDOWN`.

use std::collections::VecDeque;
use std::os::fd::RawFd;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use omnidrive_wheel_control::protocol::CanFrame;

use super::{BusError, RxEvent, Transport, TransportError};
use crate::readiness::Signal;

#[derive(Debug)]
struct Queue {
    events: VecDeque<RxEvent>,
    /// Readable while `events` is non-empty or `rx_fault` is set (raised and lowered
    /// under the bus lock, so it never disagrees with the queue); `None` if the kernel
    /// refused an eventfd, and then the endpoint just has no [`Transport::ready_fd`].
    signal: Option<Signal>,
    dropped: u64,
    tx_fault: bool,
    rx_fault: bool,
}

#[derive(Debug)]
struct State {
    queues: Vec<Queue>,
    capacity: usize,
    sent: u64,
}

#[derive(Debug)]
struct Shared {
    state: Mutex<State>,
    wake: Condvar,
}

/// The bus (cheap to clone; all clones are the same bus).
#[derive(Debug, Clone)]
pub struct InProcessBus {
    shared: Arc<Shared>,
}

/// One node on an [`InProcessBus`]; implements [`Transport`].
#[derive(Debug)]
pub struct BusEndpoint {
    shared: Arc<Shared>,
    index: usize,
    /// The queue's signal (lives as long as the bus state this endpoint keeps alive).
    fd: Option<RawFd>,
}

impl Queue {
    /// Queues `e` (or counts it dropped when full) and raises the signal.
    fn deliver(&mut self, e: RxEvent, cap: usize) {
        if self.events.len() < cap {
            // Level-triggered: only the empty → non-empty step needs the syscall.
            if self.events.is_empty() {
                self.raise();
            }
            self.events.push_back(e);
        } else {
            self.dropped += 1;
        }
    }
    fn raise(&self) {
        if let Some(s) = &self.signal {
            s.raise();
        }
    }
    fn pop(&mut self) -> Option<RxEvent> {
        let e = self.events.pop_front();
        if self.events.is_empty() && !self.rx_fault
            && let Some(s) = &self.signal
        {
            s.lower();
        }
        e
    }
}

fn lock(s: &Shared) -> MutexGuard<'_, State> {
    // The state is plain queues; a panic elsewhere cannot leave it inconsistent.
    s.state.lock().unwrap_or_else(|p| p.into_inner())
}

impl InProcessBus {
    /// A bus whose endpoints each buffer up to `capacity` received events.
    pub fn new(capacity: usize) -> Self {
        Self {
            shared: Arc::new(Shared {
                state: Mutex::new(State {
                    queues: Vec::new(),
                    capacity: capacity.max(1),
                    sent: 0,
                }),
                wake: Condvar::new(),
            }),
        }
    }

    /// Attaches a new node (allocates its queue; do this at start-up).
    pub fn endpoint(&self) -> BusEndpoint {
        let mut st = lock(&self.shared);
        let cap = st.capacity;
        let signal = Signal::new().ok();
        let fd = signal.as_ref().map(Signal::fd);
        st.queues.push(Queue {
            events: VecDeque::with_capacity(cap),
            signal,
            dropped: 0,
            tx_fault: false,
            rx_fault: false,
        });
        BusEndpoint {
            shared: self.shared.clone(),
            index: st.queues.len() - 1,
            fd,
        }
    }

    /// Delivers a bus error (e.g. bus-off) to every endpoint.
    pub fn inject_bus_error(&self, e: BusError) {
        let mut st = lock(&self.shared);
        let cap = st.capacity;
        for q in st.queues.iter_mut() {
            q.deliver(RxEvent::BusError(e), cap);
        }
        drop(st);
        self.shared.wake.notify_all();
    }

    /// Frames successfully sent on the bus so far.
    pub fn frames_sent(&self) -> u64 {
        lock(&self.shared).sent
    }
}

impl BusEndpoint {
    /// While `on`, every `send` from this endpoint fails with
    /// [`TransportError::TxQueueFull`] (a saturated SocketCAN queue, `ENOBUFS`).
    pub fn set_tx_fault(&self, on: bool) {
        lock(&self.shared).queues[self.index].tx_fault = on;
    }

    /// While `on`, every `recv` on this endpoint fails with an I/O error (`ENETDOWN`, as
    /// SocketCAN reports an interface that went down).
    pub fn set_rx_fault(&self, on: bool) {
        let mut st = lock(&self.shared);
        let q = &mut st.queues[self.index];
        q.rx_fault = on;
        // A waiter must wake to see the failure; lowered again by the next pop.
        q.raise();
    }

    /// Received events this endpoint dropped because its queue was full.
    pub fn dropped(&self) -> u64 {
        lock(&self.shared).queues[self.index].dropped
    }

    /// Events waiting in this endpoint's queue.
    pub fn pending(&self) -> usize {
        lock(&self.shared).queues[self.index].events.len()
    }

    /// Takes every waiting event without blocking, oldest first, into `out` (a helper for
    /// simulators and tests; `out` should be pre-sized to avoid allocation).
    pub fn drain_into(&self, out: &mut Vec<RxEvent>) {
        let mut st = lock(&self.shared);
        let q = &mut st.queues[self.index];
        while let Some(e) = q.pop() {
            out.push(e);
        }
    }
}

impl Transport for BusEndpoint {
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxEvent>, TransportError> {
        let deadline = Instant::now() + timeout;
        let mut st = lock(&self.shared);
        if st.queues[self.index].rx_fault {
            return Err(TransportError::Io(std::io::Error::from_raw_os_error(libc::ENETDOWN)));
        }
        loop {
            if let Some(e) = st.queues[self.index].pop() {
                return Ok(Some(e));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            st = self
                .shared
                .wake
                .wait_timeout(st, deadline - now)
                .map(|(g, _)| g)
                .unwrap_or_else(|p| p.into_inner().0);
        }
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let mut st = lock(&self.shared);
        if st.queues[self.index].tx_fault {
            return Err(TransportError::TxQueueFull);
        }
        let cap = st.capacity;
        for (i, q) in st.queues.iter_mut().enumerate() {
            if i == self.index {
                continue;
            }
            q.deliver(RxEvent::Frame(*frame), cap);
        }
        st.sent += 1;
        drop(st);
        self.shared.wake.notify_all();
        Ok(())
    }

    fn ready_fd(&self) -> Option<RawFd> {
        self.fd
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::{Frame, StandardId};

    fn frame(id: u16, b: u8) -> CanFrame {
        CanFrame::new(StandardId::new(id).unwrap(), &[b]).unwrap()
    }

    #[test]
    fn broadcast_without_echo_bounded_queues_and_faults() {
        let bus = InProcessBus::new(2);
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        let mut c = bus.endpoint();
        a.send(&frame(0x10, 1)).unwrap();
        assert_eq!(a.recv(Duration::ZERO).unwrap(), None, "no echo");
        assert_eq!(
            b.recv(Duration::ZERO).unwrap(),
            Some(RxEvent::Frame(frame(0x10, 1)))
        );
        assert_eq!(
            c.recv(Duration::ZERO).unwrap(),
            Some(RxEvent::Frame(frame(0x10, 1)))
        );
        for i in 0..3 {
            a.send(&frame(0x11, i)).unwrap();
        }
        assert_eq!(b.pending(), 2);
        assert_eq!(b.dropped(), 1);
        a.set_tx_fault(true);
        assert!(matches!(
            a.send(&frame(1, 1)),
            Err(TransportError::TxQueueFull)
        ));
        b.send(&frame(2, 2)).unwrap();
        a.set_tx_fault(false);
        assert_eq!(
            a.recv(Duration::ZERO).unwrap(),
            Some(RxEvent::Frame(frame(2, 2)))
        );
        bus.inject_bus_error(BusError::BusOff);
        assert_eq!(
            a.recv(Duration::ZERO).unwrap(),
            Some(RxEvent::BusError(BusError::BusOff))
        );
        assert_eq!(bus.frames_sent(), 5);
    }

    #[test]
    fn recv_waits_for_a_frame_from_another_thread() {
        let bus = InProcessBus::new(8);
        let mut rx = bus.endpoint();
        let mut tx = bus.endpoint();
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            tx.send(&frame(0x42, 7)).unwrap();
        });
        let start = Instant::now();
        let got = rx.recv(Duration::from_secs(5)).unwrap();
        assert_eq!(got, Some(RxEvent::Frame(frame(0x42, 7))));
        assert!(start.elapsed() < Duration::from_secs(4));
        t.join().unwrap();
        let start = Instant::now();
        assert_eq!(rx.recv(Duration::from_millis(30)).unwrap(), None);
        assert!(start.elapsed() >= Duration::from_millis(30));
    }

    #[test]
    fn ready_fd_is_readable_exactly_while_events_wait() {
        use crate::readiness::wait_readable;
        let bus = InProcessBus::new(8);
        let mut rx = bus.endpoint();
        let mut tx = bus.endpoint();
        let fd = rx.ready_fd().expect("an eventfd");
        let readable = || wait_readable([fd], Duration::ZERO).unwrap()[0];
        assert!(!readable());
        tx.send(&frame(1, 1)).unwrap();
        tx.send(&frame(2, 2)).unwrap();
        assert!(readable());
        assert!(rx.recv(Duration::ZERO).unwrap().is_some());
        assert!(readable(), "one event still queued");
        assert!(rx.recv(Duration::ZERO).unwrap().is_some());
        assert!(!readable());
        // A receive fault wakes the waiter, which then sees the error.
        rx.set_rx_fault(true);
        assert!(readable());
        assert!(rx.recv(Duration::ZERO).is_err());
        rx.set_rx_fault(false);
        assert!(rx.recv(Duration::ZERO).unwrap().is_none());
        assert!(!readable());
        // The sender's own endpoint sees nothing (no echo).
        assert!(!wait_readable([tx.ready_fd().unwrap()], Duration::ZERO).unwrap()[0]);
    }

}
