//! The one vocabulary for CAN failures the safety supervisor acts on.
//!
//! Drivers keep their own, richer error types (the Linux firmware's error frames and
//! socket errors, a microcontroller HAL's status bits) and map each to a
//! [`BusFaultKind`] with a `kind()` method, after embedded-can's
//! `Error::kind() -> ErrorKind`: the supervisor only needs to know *that* the bus can no
//! longer be trusted and in which way, not the driver's detail. Every kind latches
//! `Fault::Comms` ([`Supervisor::on_bus_fault`](crate::supervisor::Supervisor::on_bus_fault));
//! on the wire they all read as the same fault code (`FaultKind::Comms`, node 0).
//!
//! | driver condition | kind |
//! |---|---|
//! | controller bus-off | [`BusFaultKind::BusOff`] |
//! | our frames are not acknowledged (no-ack error frame) | [`BusFaultKind::WriteFailed`] |
//! | sending a frame failed (queue full, interface down, I/O error, ...) | [`BusFaultKind::WriteFailed`] |
//! | receiving failed (socket error, interface gone, ...) | [`BusFaultKind::ReadFailed`] |
//!
//! A driver error that is not tied to one operation's direction (an error frame) maps
//! on its own; one that is (a failed `send` or `recv`) is mapped with the [`BusOp`] that
//! failed ([`BusFaultKind::failed`]).

/// A CAN failure as the supervisor sees it: after one it cannot trust the bus in that
/// direction, so each kind latches `Fault::Comms`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BusFaultKind {
    /// The controller went bus-off: it no longer takes part in bus traffic.
    BusOff,
    /// Frames cannot be sent: a write failed (queue full, interface down, ...) or the
    /// bus does not acknowledge them (nobody else on the bus).
    WriteFailed,
    /// Frames cannot be received (socket error, interface gone): heartbeats and
    /// commands can no longer arrive.
    ReadFailed,
}

/// Which bus operation a driver error came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BusOp {
    /// Receiving a frame.
    Read,
    /// Sending a frame.
    Write,
}

impl BusFaultKind {
    /// The kind for a failed operation: [`BusOp::Read`] → [`BusFaultKind::ReadFailed`],
    /// [`BusOp::Write`] → [`BusFaultKind::WriteFailed`].
    pub const fn failed(op: BusOp) -> Self {
        match op {
            BusOp::Read => BusFaultKind::ReadFailed,
            BusOp::Write => BusFaultKind::WriteFailed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_maps_each_op_to_its_direction() {
        assert_eq!(BusFaultKind::failed(BusOp::Read), BusFaultKind::ReadFailed);
        assert_eq!(
            BusFaultKind::failed(BusOp::Write),
            BusFaultKind::WriteFailed
        );
    }
}
