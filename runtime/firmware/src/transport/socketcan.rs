//! Linux SocketCAN transport (`socketcan` crate, raw CAN socket).
//!
//! * **Filters**: the kernel delivers only standard ids `0x000..=0x11F` (motor nodes
//!   0..=7 and the firmware block), so a flood of foreign traffic costs the loop
//!   nothing; with `kernel_filter = false` everything is delivered and the supervisor
//!   counts what it ignores.
//! * **Error frames**: every error class is subscribed; bus-off and missing ACK become
//!   [`BusError`]s the loop treats as comms faults.
//! * **Timeouts**: `recv` blocks at most the given timeout (SO_RCVTIMEO), `send` at most
//!   [`WRITE_TIMEOUT`]; `ENOBUFS` is [`TransportError::TxQueueFull`], never a panic.

use std::io::ErrorKind;
use std::time::Duration;

use omnidrive_wheel_control::protocol::CanFrame;
use socketcan::{CanFilter, CanSocket, EmbeddedFrame, Socket, SocketOptions};

use super::{BusError, RxEvent, Transport, TransportError};

/// Longest a `send` may block on a full socket buffer.
pub const WRITE_TIMEOUT: Duration = Duration::from_millis(2);

/// See the module docs.
#[derive(Debug)]
pub struct SocketCanTransport {
    iface: String,
    sock: CanSocket,
    current_timeout: Option<Duration>,
    nonblocking: bool,
}

/// Whether this kernel can create an `AF_CAN` raw socket at all.
pub fn af_can_supported() -> bool {
    // SAFETY: plain socket(2)/close(2) with constant arguments; the descriptor is closed
    // before returning and never escapes.
    unsafe {
        let fd = libc::socket(libc::AF_CAN, libc::SOCK_RAW, libc::CAN_RAW);
        if fd < 0 {
            return false;
        }
        libc::close(fd);
        true
    }
}

fn map_open_error(iface: &str, e: std::io::Error) -> TransportError {
    match e.raw_os_error() {
        Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT) => TransportError::NoAfCan,
        Some(libc::ENODEV) | Some(libc::ENXIO) => TransportError::Interface {
            iface: iface.into(),
            reason: format!(
                "no such interface; create it, e.g. `ip link add dev {iface} type vcan && ip link set up {iface}`"
            ),
        },
        Some(libc::ENETDOWN) => TransportError::Interface {
            iface: iface.into(),
            reason: format!("interface is down; `ip link set up {iface}`"),
        },
        _ => TransportError::Io(e),
    }
}

/// Receive buffer asked for: thousands of frames, so a firmware that stalls for a
/// second (a loaded or emulated machine, a debugger) finds its backlog instead of a
/// kernel that dropped it (the default holds ~200 CAN frames).
pub const RECEIVE_BUFFER_BYTES: libc::c_int = 4 << 20;

/// Raises the socket's receive buffer (`SO_RCVBUFFORCE` when privileged, else
/// `SO_RCVBUF`, which the kernel caps at `net.core.rmem_max`); returns what it got.
fn enlarge_receive_buffer(sock: &CanSocket) -> Option<usize> {
    use std::os::fd::AsRawFd;
    let fd = sock.as_raw_fd();
    let v = RECEIVE_BUFFER_BYTES;
    let len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    for opt in [libc::SO_RCVBUFFORCE, libc::SO_RCVBUF] {
        // SAFETY: setsockopt with a pointer to a live c_int and its size.
        let rc = unsafe { libc::setsockopt(fd, libc::SOL_SOCKET, opt, (&v as *const libc::c_int).cast(), len) };
        if rc == 0 {
            break;
        }
    }
    let mut got: libc::c_int = 0;
    let mut got_len = len;
    // SAFETY: getsockopt into a live c_int with its size.
    let rc = unsafe {
        libc::getsockopt(fd, libc::SOL_SOCKET, libc::SO_RCVBUF, (&mut got as *mut libc::c_int).cast(), &mut got_len)
    };
    (rc == 0).then_some(got as usize)
}

impl SocketCanTransport {
    /// Opens `iface`, installs the id filter (when `kernel_filter`) and the error mask.
    pub fn open(iface: &str, kernel_filter: bool) -> Result<Self, TransportError> {
        if !af_can_supported() {
            return Err(TransportError::NoAfCan);
        }
        let sock = CanSocket::open(iface).map_err(|e| map_open_error(iface, e))?;
        if kernel_filter {
            // 0x000..=0x0FF (mask 0x700) and 0x100..=0x11F (mask 0x7E0), standard ids only
            // (the EFF flag is part of the mask and must be 0).
            let eff_rtr = libc::CAN_EFF_FLAG;
            sock.set_filters(&[
                CanFilter::new(0x000, 0x700 | eff_rtr),
                CanFilter::new(0x100, 0x7E0 | eff_rtr),
            ])?;
        }
        sock.set_error_filter(libc::CAN_ERR_MASK)?;
        sock.set_write_timeout(WRITE_TIMEOUT)?;
        let rcvbuf = enlarge_receive_buffer(&sock);
        tracing::debug!(iface, rcvbuf, "SocketCAN receive buffer");
        Ok(Self {
            iface: iface.into(),
            sock,
            current_timeout: None,
            nonblocking: false,
        })
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }
}

fn classify_error_bits(bits: u32, data: &[u8]) -> BusError {
    if bits & libc::CAN_ERR_BUSOFF != 0 {
        BusError::BusOff
    } else if bits & libc::CAN_ERR_ACK != 0 {
        BusError::NoAck
    } else if bits & libc::CAN_ERR_RESTARTED != 0 {
        BusError::Restarted
    } else if bits & libc::CAN_ERR_CRTL != 0 {
        BusError::Controller(data.get(1).copied().unwrap_or(0))
    } else {
        BusError::Other(bits)
    }
}

impl Transport for SocketCanTransport {
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxEvent>, TransportError> {
        // A zero timeout is a non-blocking read: SO_RCVTIMEO of 0 would block forever, and
        // even the shortest timeout sleeps at least one scheduler tick (4 ms at HZ=250, far
        // more under emulation) when nothing is queued. `current_timeout` None = the
        // socket is in non-blocking mode. A `send` while in that mode fails at once on a
        // full queue instead of waiting up to WRITE_TIMEOUT; SocketCAN reports a full
        // qdisc queue as ENOBUFS without blocking anyway, so both end as TxQueueFull.
        if timeout.is_zero() {
            if self.current_timeout.is_some() || !self.nonblocking {
                self.sock.set_nonblocking(true)?;
                self.nonblocking = true;
                self.current_timeout = None;
            }
        } else {
            if self.nonblocking {
                self.sock.set_nonblocking(false)?;
                self.nonblocking = false;
            }
            if self.current_timeout != Some(timeout) {
                self.sock.set_read_timeout(timeout)?;
                self.current_timeout = Some(timeout);
            }
        }
        match self.sock.read_frame() {
            Ok(socketcan::CanFrame::Data(d)) => {
                Ok(CanFrame::new(d.id(), d.data()).map(RxEvent::Frame))
            }
            Ok(socketcan::CanFrame::Remote(r)) => {
                Ok(CanFrame::new_remote(r.id(), r.dlc()).map(RxEvent::Frame))
            }
            Ok(socketcan::CanFrame::Error(e)) => Ok(Some(RxEvent::BusError(classify_error_bits(
                e.error_bits(),
                e.data(),
            )))),
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                Ok(None)
            }
            Err(e) if e.raw_os_error() == Some(libc::ENETDOWN) => Err(TransportError::Interface {
                iface: self.iface.clone(),
                reason: "interface went down".into(),
            }),
            Err(e) => Err(e.into()),
        }
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let out = if frame.is_remote_frame() {
            socketcan::CanFrame::new_remote(frame.id(), frame.dlc())
        } else {
            socketcan::CanFrame::new(frame.id(), frame.data())
        };
        let Some(out) = out else {
            return Err(TransportError::Io(std::io::Error::new(
                ErrorKind::InvalidInput,
                "frame not representable",
            )));
        };
        match self.sock.write_frame(&out) {
            Ok(()) => Ok(()),
            Err(e)
                if e.raw_os_error() == Some(libc::ENOBUFS) || e.kind() == ErrorKind::WouldBlock =>
            {
                Err(TransportError::TxQueueFull)
            }
            Err(e) if e.raw_os_error() == Some(libc::ENETDOWN) => Err(TransportError::Interface {
                iface: self.iface.clone(),
                reason: "interface went down".into(),
            }),
            Err(e) => Err(e.into()),
        }
    }

    fn ready_fd(&self) -> Option<std::os::fd::RawFd> {
        use std::os::fd::AsRawFd;
        Some(self.sock.as_raw_fd())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_classes() {
        assert_eq!(
            classify_error_bits(libc::CAN_ERR_BUSOFF | libc::CAN_ERR_CRTL, &[0; 8]),
            BusError::BusOff
        );
        assert_eq!(
            classify_error_bits(libc::CAN_ERR_ACK, &[0; 8]),
            BusError::NoAck
        );
        assert_eq!(
            classify_error_bits(libc::CAN_ERR_CRTL, &[0, 0x10, 0, 0, 0, 0, 0, 0]),
            BusError::Controller(0x10)
        );
        assert_eq!(
            classify_error_bits(libc::CAN_ERR_RESTARTED, &[0; 8]),
            BusError::Restarted
        );
        assert!(BusError::BusOff.is_fault() && !BusError::Restarted.is_fault());
    }

    #[test]
    fn open_without_af_can_says_where_to_run() {
        if af_can_supported() {
            // A kernel with CAN: a missing interface is named with the fix.
            let err = SocketCanTransport::open("omnidrv_nx0", true).unwrap_err();
            assert!(err.to_string().contains("ip link add"), "{err}");
        } else {
            let err = SocketCanTransport::open("vcan0", true).unwrap_err();
            assert!(matches!(err, TransportError::NoAfCan));
            assert!(err.to_string().contains("tests/vm/run-in-vm"), "{err}");
        }
    }
}
