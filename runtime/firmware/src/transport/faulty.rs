//! A [`Transport`] wrapper that injects bus faults — lost, corrupted and refused frames —
//! beside [`super::log::LoggingTransport`]: the same faults wrap the in-process bus and
//! SocketCAN alike, so a scenario tested in-process runs unchanged on `vcan0`. Faults are
//! counted, deterministic (every n-th frame) and can change between calls.

use std::time::Duration;

use embedded_can::Frame;
use omnidrive_wheel_control::protocol::CanFrame;

use super::{RxEvent, Transport, TransportError};

/// What goes wrong on the wire. `Default` = nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TransportFaults {
    /// Loses every n-th received frame (0 = none).
    pub drop_rx_every: u32,
    /// Loses every n-th sent frame: `send` reports success, nothing goes out (0 = none).
    pub drop_tx_every: u32,
    /// Flips bit 0 of byte 0 of every n-th received frame that has data (0 = none).
    pub corrupt_rx_every: u32,
    /// Refuses every n-th send with `TxQueueFull`, as a saturated or bus-off controller
    /// does (0 = none).
    pub refuse_tx_every: u32,
}

/// How many frames each fault hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FaultCounts {
    /// Received frames lost.
    pub rx_dropped: u64,
    /// Sent frames lost.
    pub tx_dropped: u64,
    /// Received frames corrupted.
    pub rx_corrupted: u64,
    /// Sends refused.
    pub tx_refused: u64,
}

/// See the module docs.
#[derive(Debug)]
pub struct FaultyTransport<T> {
    inner: T,
    /// Active faults.
    pub faults: TransportFaults,
    counts: FaultCounts,
    rx_n: u32,
    tx_n: u32,
}

fn nth(n: u32, every: u32) -> bool {
    every > 0 && n.is_multiple_of(every)
}

impl<T: Transport> FaultyTransport<T> {
    /// `inner` with `faults`.
    pub fn new(inner: T, faults: TransportFaults) -> Self {
        Self {
            inner,
            faults,
            counts: FaultCounts::default(),
            rx_n: 0,
            tx_n: 0,
        }
    }

    /// What the faults hit so far.
    pub fn counts(&self) -> FaultCounts {
        self.counts
    }

    /// The wrapped transport.
    pub fn inner_mut(&mut self) -> &mut T {
        &mut self.inner
    }
}

impl<T: Transport> Transport for FaultyTransport<T> {
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxEvent>, TransportError> {
        loop {
            let ev = self.inner.recv(timeout)?;
            let Some(RxEvent::Frame(f)) = ev else {
                return Ok(ev);
            };
            self.rx_n = self.rx_n.wrapping_add(1);
            if nth(self.rx_n, self.faults.drop_rx_every) {
                self.counts.rx_dropped += 1;
                if timeout.is_zero() {
                    continue;
                }
                return Ok(None);
            }
            if nth(self.rx_n, self.faults.corrupt_rx_every) && !f.data().is_empty() {
                let mut d = [0u8; 8];
                let n = f.data().len();
                d[..n].copy_from_slice(f.data());
                d[0] ^= 1;
                if let Some(g) = <CanFrame as Frame>::new(f.id(), &d[..n]) {
                    self.counts.rx_corrupted += 1;
                    return Ok(Some(RxEvent::Frame(g)));
                }
            }
            return Ok(Some(RxEvent::Frame(f)));
        }
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.tx_n = self.tx_n.wrapping_add(1);
        if nth(self.tx_n, self.faults.refuse_tx_every) {
            self.counts.tx_refused += 1;
            return Err(TransportError::TxQueueFull);
        }
        if nth(self.tx_n, self.faults.drop_tx_every) {
            self.counts.tx_dropped += 1;
            return Ok(());
        }
        self.inner.send(frame)
    }

    fn ready_fd(&self) -> Option<std::os::fd::RawFd> {
        self.inner.ready_fd()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::inproc::InProcessBus;

    #[test]
    fn every_nth_frame_is_hit_and_counted() {
        let bus = InProcessBus::new(64);
        let mut a = FaultyTransport::new(
            bus.endpoint(),
            TransportFaults {
                drop_tx_every: 3,
                refuse_tx_every: 5,
                ..Default::default()
            },
        );
        let mut b = FaultyTransport::new(
            bus.endpoint(),
            TransportFaults {
                drop_rx_every: 2,
                corrupt_rx_every: 3,
                ..Default::default()
            },
        );
        let f = CanFrame::parse_candump("02D#0000000000000000").unwrap();
        let mut refused = 0;
        for _ in 0..10 {
            if a.send(&f).is_err() {
                refused += 1;
            }
        }
        // Sends 1..=10: 5 and 10 refused, 3, 6, 9 dropped, 5 reach the bus.
        assert_eq!((refused, a.counts().tx_refused, a.counts().tx_dropped), (2, 2, 3));
        let mut got = Vec::new();
        while let Some(RxEvent::Frame(g)) = b.recv(Duration::ZERO).unwrap() {
            got.push(g);
        }
        // Of the 5 received: 2 and 4 dropped; 3 corrupted.
        assert_eq!(got.len(), 3);
        assert_eq!(b.counts().rx_dropped, 2);
        assert_eq!(got.iter().filter(|g| g.data()[0] == 1).count(), 1);
    }
}
