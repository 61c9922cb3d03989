//! Fuzz target: arbitrary bytes → a stream of CAN frames and supervisor operations.
//! The decoders (CANSimple, firmware, bus demux, candump text) and the supervisor
//! must never panic, and the supervisor must keep its safety invariants: until it is
//! armed it sends nothing but stop frames (Estop, zero velocity, IDLE, and those only
//! after an e-stop/fault); CLOSED_LOOP is only requested while Arming; no non-finite
//! value is ever encoded; no non-zero velocity is sent outside Running; and a tick
//! never emits more than MAX_FRAMES_PER_TICK frames.
#![no_main]

use embedded_can::{ExtendedId, Frame, Id, StandardId};
use libfuzzer_sys::fuzz_target;
use omnidrive_wheel_control::time::Instant;
use omnidrive_wheel_control::cansimple::{self, AxisState, Message};
use omnidrive_wheel_control::protocol::{self, BusMessage, CanFrame, firmware};
use omnidrive_wheel_control::supervisor::{
    EStopSource, FrameBuf, MAX_FRAMES_PER_TICK, State, Supervisor, SupervisorConfig, TickBuf,
};
use omnidrive_wheel_control::bus_fault::BusFaultKind;

fn frame_from(bytes: &[u8]) -> Option<CanFrame> {
    // [flags, id0, id1, id2, id3, dlc, data0..8]
    if bytes.len() < 6 {
        return None;
    }
    let flags = bytes[0];
    let raw = u32::from_le_bytes([bytes[1], bytes[2], bytes[3], bytes[4]]);
    let id: Id = if flags & 1 != 0 {
        ExtendedId::new(raw & 0x1FFF_FFFF)?.into()
    } else {
        StandardId::new((raw & 0x7FF) as u16)?.into()
    };
    let dlc = (bytes[5] & 0x0F).min(8) as usize;
    if flags & 2 != 0 {
        return CanFrame::new_remote(id, dlc);
    }
    let data = &bytes[6..];
    let n = dlc.min(data.len());
    CanFrame::new(id, &data[..n])
}

fn is_stop(msg: &Message) -> bool {
    match msg {
        Message::Estop => true,
        Message::SetInputVel { vel, torque_ff } => *vel == 0.0 && *torque_ff == 0.0,
        Message::SetAxisState(s) => *s == AxisState::IDLE,
        _ => false,
    }
}

fn check_outgoing(f: &CanFrame, state_before: State, state_after: State, ever_armed: bool) {
    let (_, msg) = cansimple::decode(f).expect("supervisor emitted an undecodable frame");
    if !ever_armed {
        assert!(is_stop(&msg), "{msg:?} sent although never armed");
    }
    if msg == Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL) {
        assert_eq!(
            state_before,
            State::Arming,
            "CLOSED_LOOP requested outside Arming"
        );
    }
    if let Message::SetInputVel { vel, torque_ff } = msg {
        assert!(vel.is_finite() && torque_ff.is_finite());
        if vel != 0.0 {
            assert_eq!(
                state_before,
                State::Running,
                "non-zero velocity outside Running"
            );
            assert_eq!(
                state_after,
                State::Running,
                "non-zero velocity outside Running"
            );
        }
    }
}

fuzz_target!(|data: &[u8]| {
    // 1. Every decoder on the raw bytes as one frame.
    if let Some(f) = frame_from(data) {
        let _ = cansimple::decode(&f);
        let _ = firmware::decode(&f);
        if let Ok(m) = protocol::decode_bus(&f) {
            let g: CanFrame = protocol::encode_bus(&m).expect("decoded message must re-encode");
            assert_eq!(protocol::decode_bus(&g), Ok(m));
            if let BusMessage::Motor { msg, .. } = m {
                let _ = cansimple::cmd_name(msg.cmd());
            }
        }
    }
    // 2. The candump text parser.
    if let Ok(s) = core::str::from_utf8(data) {
        if let Ok(f) = CanFrame::parse_candump(s) {
            assert_eq!(CanFrame::parse_candump(&format!("{f}")), Ok(f));
        }
        let _ = protocol::frame::parse_candump_log_line(s);
    }
    // 3. The supervisor driven by a stream of operations.
    let Ok(mut sup) = Supervisor::new(SupervisorConfig::default()) else {
        return;
    };
    let mut now = 0u64;
    let mut ever_armed = false;
    let mut rest = data;
    while let Some((&op, tail)) = rest.split_first() {
        rest = tail;
        now = now.saturating_add(u64::from(op >> 3) * 1_000);
        match op & 7 {
            0 | 1 => {
                let take = rest.len().min(14);
                if let Some(f) = frame_from(&rest[..take]) {
                    sup.on_frame(Instant::from_micros(now), &f);
                }
                rest = &rest[take..];
            }
            2 => {
                let before = sup.state();
                let mut buf: TickBuf<CanFrame> = FrameBuf::new();
                let n = sup.tick(Instant::from_micros(now), &mut buf).expect("a TickBuf always has room");
                assert!(n <= MAX_FRAMES_PER_TICK && n == buf.len());
                if !ever_armed && !before.is_latched() && !sup.state().is_latched() {
                    assert_eq!(n, 0, "frames sent although never armed nor latched");
                }
                for f in buf.iter() {
                    check_outgoing(f, before, sup.state(), ever_armed);
                }
            }
            3 => {
                if sup.arm(Instant::from_micros(now)).is_ok() {
                    ever_armed = true;
                }
            }
            4 => {
                let take = rest.len().min(12);
                let mut v = [0f32; 3];
                for (i, c) in rest[..take].chunks_exact(4).enumerate() {
                    v[i] = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
                }
                rest = &rest[take..];
                let _ = sup.set_wheel_setpoints(Instant::from_micros(now), v);
            }
            5 => {
                let _ = sup.clear(Instant::from_micros(now));
            }
            6 => sup.disarm(Instant::from_micros(now)),
            _ => match op >> 6 {
                0 => sup.estop(Instant::from_micros(now), EStopSource::Host),
                1 => sup.on_bus_fault(Instant::from_micros(now), BusFaultKind::BusOff),
                2 => now = now.saturating_sub(5_000), // clocks that jump back
                _ => {
                    let mut tiny: FrameBuf<CanFrame, 1> = FrameBuf::new();
                    let _ = sup.tick(Instant::from_micros(now), &mut tiny);
                }
            },
        }
        if matches!(sup.state(), State::Arming | State::Running) {
            ever_armed = true;
        }
    }
    let _ = sup.rx_counters().total();
});
