//! Checks that the `socketcan` crate (the one the firmware uses) works on an interface:
//! opens two raw sockets, sets a filter, the error mask and a read timeout, round-trips
//! frames between them and checks that a filtered-out frame is not delivered.
//!
//! Run where vcan0 exists, e.g. `tests/vm/run-in-vm target-vm/debug/omnidrive-socketcan-probe vcan0`.
//! Prints one summary line; exits 1 with the reason on any failure.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use socketcan::{
    CanFilter, CanFrame, CanSocket, EmbeddedFrame, IoErrorKind, Socket, SocketOptions, StandardId,
};

/// Frames sent in the round-trip test.
const ROUND_TRIPS: usize = 100;
/// ODrive CANSimple Set_Input_Vel for node 1 (DESIGN.md test vector): id 0x02D.
const SET_INPUT_VEL_NODE1: u16 = 0x02D;
/// An id the receiver's filter must drop.
const FILTERED_OUT: u16 = 0x041;

fn main() -> ExitCode {
    let iface = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "vcan0".to_owned());
    match probe(&iface) {
        Ok(summary) => {
            println!("{summary}");
            ExitCode::SUCCESS
        }
        Err(why) => {
            eprintln!("socketcan probe on {iface}: {why}");
            ExitCode::FAILURE
        }
    }
}

fn std_id(raw: u16) -> Result<StandardId, String> {
    StandardId::new(raw).ok_or_else(|| format!("{raw:#x} is not an 11-bit id"))
}

fn probe(iface: &str) -> Result<String, String> {
    let open = |what: &str| {
        CanSocket::open(iface).map_err(|e| format!("opening the {what} socket failed: {e}"))
    };
    let tx = open("sending")?;
    let rx = open("receiving")?;
    rx.set_filters(&[CanFilter::new(u32::from(SET_INPUT_VEL_NODE1), 0x7FF)])
        .map_err(|e| format!("set_filters: {e}"))?;
    rx.set_error_filter_accept_all()
        .map_err(|e| format!("error mask: {e}"))?;
    rx.set_read_timeout(Duration::from_secs(5))
        .map_err(|e| format!("read timeout: {e}"))?;

    // -2.5 rev/s, 0.25 Nm feed-forward: 00 00 20 C0 00 00 80 3E.
    let mut want = [0u8; 8];
    want[..4].copy_from_slice(&(-2.5f32).to_le_bytes());
    want[4..].copy_from_slice(&0.25f32.to_le_bytes());
    if want != [0x00, 0x00, 0x20, 0xC0, 0x00, 0x00, 0x80, 0x3E] {
        return Err(format!(
            "f32 encoding is not little-endian IEEE-754: {want:02X?}"
        ));
    }

    let blocked = CanFrame::new(std_id(FILTERED_OUT)?, &[0, 0, 0, 0, 8, 0, 0, 0])
        .ok_or("cannot build the filtered-out frame")?;
    tx.write_frame(&blocked)
        .map_err(|e| format!("write: {e}"))?;

    let mut latencies = Vec::with_capacity(ROUND_TRIPS);
    for i in 0..ROUND_TRIPS {
        let mut data = want;
        data[7] = data[7].wrapping_add(u8::try_from(i % 256).unwrap_or(0));
        let frame = CanFrame::new(std_id(SET_INPUT_VEL_NODE1)?, &data)
            .ok_or("cannot build the Set_Input_Vel frame")?;
        let t0 = Instant::now();
        tx.write_frame(&frame)
            .map_err(|e| format!("write {i}: {e}"))?;
        let got = rx.read_frame().map_err(|e| format!("read {i}: {e}"))?;
        latencies.push(t0.elapsed());
        let got_id = match got.id() {
            socketcan::Id::Standard(id) => id.as_raw(),
            socketcan::Id::Extended(id) => {
                return Err(format!("frame {i}: got extended id {:#x}", id.as_raw()));
            }
        };
        if got_id != SET_INPUT_VEL_NODE1 || got.data() != data {
            return Err(format!(
                "frame {i}: sent {SET_INPUT_VEL_NODE1:03X}#{data:02X?}, got {got_id:03X}#{:02X?} \
                 (a filtered-out {FILTERED_OUT:03X} frame must never arrive)",
                got.data()
            ));
        }
    }

    // Nothing else may be queued: the read must time out, not return the 0x041 frame.
    rx.set_read_timeout(Duration::from_millis(200))
        .map_err(|e| format!("read timeout: {e}"))?;
    match rx.read_frame() {
        Ok(f) => return Err(format!("filter leaked a frame: {f:?}")),
        Err(e) if matches!(e.kind(), IoErrorKind::WouldBlock | IoErrorKind::TimedOut) => {}
        Err(e) => return Err(format!("expected a read timeout, got {e}")),
    }

    latencies.sort();
    let p50 = latencies[latencies.len() / 2];
    let max = latencies[latencies.len() - 1];
    Ok(format!(
        "socketcan {iface}: {ROUND_TRIPS}/{ROUND_TRIPS} frames round-tripped, filter dropped \
         {FILTERED_OUT:#05x}, read timeout works; latency p50 {} us, max {} us",
        p50.as_micros(),
        max.as_micros()
    ))
}
