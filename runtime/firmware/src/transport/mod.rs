//! The CAN bus as the firmware sees it: receive one event with a timeout, send one
//! frame. Every failure is a value ([`TransportError`] or [`RxEvent::BusError`]) that the
//! main loop turns into a comms fault through its `kind()`, a [`BusFaultKind`]; nothing
//! here panics on bus trouble.
//!
//! * [`socketcan::SocketCanTransport`] — Linux SocketCAN (`vcan0`, `can0`);
//! * [`inproc::InProcessBus`] — a broadcast bus inside one process (demo, tests), with
//!   bounded queues and optional fault injection;
//! * [`log::LoggingTransport`] — wraps either and writes a `candump -L` log;
//! * [`faulty::FaultyTransport`] — wraps either and loses, corrupts or refuses frames.

pub mod faulty;
pub mod inproc;
pub mod log;
pub mod socketcan;

use std::os::fd::RawFd;
use std::time::Duration;

use omnidrive_wheel_control::bus_fault::{BusFaultKind, BusOp};
use omnidrive_wheel_control::protocol::CanFrame;
use thiserror::Error;

/// A bus-level problem reported by the controller (SocketCAN error frames).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BusError {
    /// The controller went bus-off: it no longer takes part in bus traffic.
    BusOff,
    /// Controller problem (error-passive, RX/TX overflow, ...); raw `CAN_ERR_CRTL_*` byte.
    Controller(u8),
    /// No acknowledgement of our transmissions (nobody else on the bus).
    NoAck,
    /// Any other error class; raw `CAN_ERR_*` class bits.
    Other(u32),
    /// The controller restarted after bus-off.
    Restarted,
}

impl BusError {
    /// What this error frame means for the supervisor: `None` for the ones it does not
    /// act on (controller warnings, other classes, restarted). No-ack means our frames do
    /// not get onto the bus, a write failure.
    pub fn kind(&self) -> Option<BusFaultKind> {
        match self {
            BusError::BusOff => Some(BusFaultKind::BusOff),
            BusError::NoAck => Some(BusFaultKind::WriteFailed),
            BusError::Controller(_) | BusError::Other(_) | BusError::Restarted => None,
        }
    }

    /// Whether the firmware must treat this as a comms fault (stop, latch): it has a
    /// [`BusError::kind`].
    pub fn is_fault(&self) -> bool {
        self.kind().is_some()
    }
}

/// One received item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RxEvent {
    /// A data or remote frame.
    Frame(CanFrame),
    /// An error frame.
    BusError(BusError),
}

/// Why a transport operation failed.
#[derive(Debug, Error)]
pub enum TransportError {
    /// The kernel's transmit queue is full (`ENOBUFS`): the bus is saturated or down.
    #[error("CAN transmit queue full (ENOBUFS): bus saturated, disconnected or bus-off")]
    TxQueueFull,
    /// The interface does not exist or is down.
    #[error("CAN interface {iface:?}: {reason}")]
    Interface {
        /// Interface name.
        iface: String,
        /// What is wrong and what to do.
        reason: String,
    },
    /// The kernel has no SocketCAN.
    #[error(
        "AF_CAN not supported by this kernel: run inside tests/vm/run-in-vm (or load the can, can-raw and vcan modules)"
    )]
    NoAfCan,
    /// The other end of an in-process bus is gone.
    #[error("CAN bus closed")]
    Closed,
    /// Any other I/O error.
    #[error("CAN I/O error: {0}")]
    Io(#[from] std::io::Error),
}

impl TransportError {
    /// What this error means for the supervisor, given the operation that returned it
    /// ([`Transport::recv`] = [`BusOp::Read`], [`Transport::send`] = [`BusOp::Write`]):
    /// every variant is a failure of that direction.
    pub fn kind(&self, op: BusOp) -> BusFaultKind {
        match self {
            TransportError::TxQueueFull
            | TransportError::Interface { .. }
            | TransportError::NoAfCan
            | TransportError::Closed
            | TransportError::Io(_) => BusFaultKind::failed(op),
        }
    }
}

/// A CAN bus endpoint.
pub trait Transport {
    /// Waits up to `timeout` for one frame or bus error. `Ok(None)` = timeout. A zero
    /// timeout polls.
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxEvent>, TransportError>;
    /// Queues one frame for transmission without blocking for long.
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError>;
    /// A descriptor that `poll(2)` reports readable while [`Transport::recv`] has
    /// something to return (an event or an error), so the main loop can wait on the bus
    /// and the camera at once ([`crate::readiness`]). `None`: only `recv`'s own timeout
    /// can wait on this transport.
    fn ready_fd(&self) -> Option<RawFd> {
        None
    }
}

impl<T: Transport + ?Sized> Transport for Box<T> {
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxEvent>, TransportError> {
        (**self).recv(timeout)
    }
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        (**self).send(frame)
    }
    fn ready_fd(&self) -> Option<RawFd> {
        (**self).ready_fd()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_error_kinds() {
        for (e, kind) in [
            (BusError::BusOff, Some(BusFaultKind::BusOff)),
            (BusError::NoAck, Some(BusFaultKind::WriteFailed)),
            (BusError::Controller(0x10), None),
            (BusError::Controller(0), None),
            (BusError::Other(0x0000_0008), None),
            (BusError::Restarted, None),
        ] {
            assert_eq!(e.kind(), kind, "{e:?}");
            assert_eq!(e.is_fault(), kind.is_some(), "{e:?}");
        }
    }

    #[test]
    fn transport_error_kinds_follow_the_operation() {
        let all = || {
            [
                TransportError::TxQueueFull,
                TransportError::Interface {
                    iface: "can0".into(),
                    reason: "down".into(),
                },
                TransportError::NoAfCan,
                TransportError::Closed,
                TransportError::Io(std::io::Error::from_raw_os_error(libc::ENETDOWN)),
            ]
        };
        for e in all() {
            assert_eq!(e.kind(BusOp::Read), BusFaultKind::ReadFailed, "{e:?}");
            assert_eq!(e.kind(BusOp::Write), BusFaultKind::WriteFailed, "{e:?}");
        }
    }
}
