//! Python bridge → Rust: every frame `omnidrive.bridge` sends, written to a candump
//! `-L` log by python-can's `Logger`, must decode with the Rust codec
//! (`protocol::decode_bus`) to exactly the message the bridge was asked to send, and
//! re-encode to the same bytes.
//!
//! Inputs: a candump log and an expectation file with one line per frame,
//! `<DBC message name> key=value ...` (written by
//! `host/python/tests/test_bridge_roundtrip.py` from the *commands*, not from the
//! bytes). `OMNIDRIVE_BRIDGE_LOG` / `OMNIDRIVE_BRIDGE_EXPECT` point at a fresh pair
//! (the pytest sets them); without them the committed fixture in
//! `host/python/tests/bridge_data/` is checked, so `cargo test` alone still covers the
//! Python-made log. The reverse direction (Rust-encoded frames decoded by the bridge)
//! is the pytest's, fed by the `dbc_vectors` example of wheel-control.
//!
//! python-can 4.6 appends a direction flag (` T` sent / ` R` received) to each
//! candump line, which `candump -L` does not write and
//! `frame::parse_candump_log_line` does not accept; [`strip_direction`] removes it
//! and the test counts how many lines carried one.

use std::collections::HashMap;
use std::path::PathBuf;

use omnidrive_tests::workspace_root;
use omnidrive_wheel_control::cansimple::{Message, NodeId};
use omnidrive_wheel_control::protocol::firmware::{FwMessage, Mode, TeleopVelocity};
use omnidrive_wheel_control::protocol::frame::parse_candump_log_line;
use omnidrive_wheel_control::protocol::{BusMessage, CanFrame, decode_bus, encode_bus};

/// Removes python-can's trailing ` T` / ` R` direction flag; says whether there was one.
fn strip_direction(line: &str) -> (&str, bool) {
    let t = line.trim_end();
    match t.rsplit_once(' ') {
        Some((head, "T")) | Some((head, "R")) => (head, true),
        _ => (t, false),
    }
}

fn kv(fields: &[&str]) -> Result<HashMap<String, String>, String> {
    fields
        .iter()
        .map(|f| {
            f.split_once('=')
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .ok_or_else(|| format!("field `{f}` is not key=value"))
        })
        .collect()
}

fn get<T: std::str::FromStr>(m: &HashMap<String, String>, k: &str) -> Result<T, String> {
    m.get(k)
        .ok_or_else(|| format!("missing `{k}`"))?
        .parse::<T>()
        .map_err(|_| format!("`{k}` = {:?} does not parse", m[k]))
}

/// m/s or rad/s as written by Python → the i16 milli-units on the wire.
fn milli(m: &HashMap<String, String>, k: &str) -> Result<i16, String> {
    let v: f64 = get(m, k)?;
    let q = (v * 1000.0).round();
    if !(i16::MIN as f64..=i16::MAX as f64).contains(&q) {
        return Err(format!("`{k}` = {v} is outside the i16 milli-unit range"));
    }
    Ok(q as i16)
}

/// The message an expectation line describes.
fn expected(line: &str) -> Result<BusMessage, String> {
    let mut it = line.split_whitespace();
    let name = it.next().ok_or("empty expectation line")?;
    let rest: Vec<&str> = it.collect();
    let m = kv(&rest)?;
    let fw = |f| Ok(BusMessage::Firmware(f));
    match name {
        "Fw_Estop" => fw(FwMessage::Estop),
        "Fw_Arm" => fw(FwMessage::Arm),
        "Fw_Disarm" => fw(FwMessage::Disarm),
        "Fw_Clear_Fault" => fw(FwMessage::ClearFault),
        "Fw_Set_Mode" => fw(FwMessage::SetMode(match get::<u8>(&m, "mode")? {
            0 => Mode::Auto,
            1 => Mode::Teleop,
            v => return Err(format!("mode {v}")),
        })),
        "Fw_Teleop_Action" => fw(FwMessage::TeleopAction(get(&m, "action")?)),
        "Fw_Teleop_Step" => fw(FwMessage::TeleopStep {
            dx: get(&m, "dx")?,
            dy: get(&m, "dy")?,
        }),
        "Fw_Teleop_Velocity" => fw(FwMessage::TeleopVelocity(TeleopVelocity {
            vx_mm_s: milli(&m, "vx")?,
            vy_mm_s: milli(&m, "vy")?,
            omega_mrad_s: milli(&m, "omega")?,
        })),
        n if n.starts_with("Axis") && n.ends_with("_Estop") => {
            let node: u8 = n["Axis".len()..n.len() - "_Estop".len()]
                .parse()
                .map_err(|_| format!("bad node in {n}"))?;
            let node = NodeId::new(node).ok_or_else(|| format!("node {node} out of range"))?;
            Ok(BusMessage::Motor {
                node,
                msg: Message::Estop,
            })
        }
        other => Err(format!(
            "the bridge does not send `{other}`; extend this test"
        )),
    }
}

fn inputs() -> (PathBuf, PathBuf) {
    match (
        std::env::var_os("OMNIDRIVE_BRIDGE_LOG"),
        std::env::var_os("OMNIDRIVE_BRIDGE_EXPECT"),
    ) {
        (Some(l), Some(e)) => (l.into(), e.into()),
        (None, None) => {
            let d = workspace_root().join("host/python/tests/bridge_data");
            (d.join("bridge_sent.log"), d.join("bridge_sent.expect"))
        }
        _ => panic!("set both OMNIDRIVE_BRIDGE_LOG and OMNIDRIVE_BRIDGE_EXPECT, or neither"),
    }
}

#[test]
fn bridge_frames_decode_identically_in_rust() {
    let (log_path, expect_path) = inputs();
    let log = std::fs::read_to_string(&log_path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", log_path.display()));
    let exp = std::fs::read_to_string(&expect_path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", expect_path.display()));
    let frames: Vec<&str> = log.lines().filter(|l| !l.trim().is_empty()).collect();
    let wants: Vec<&str> = exp
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .collect();
    assert!(!frames.is_empty(), "{} has no frames", log_path.display());
    assert_eq!(
        frames.len(),
        wants.len(),
        "frames in the log vs lines in the expectation file"
    );

    let mut flagged = 0;
    let mut last_t = 0u64;
    for (i, (line, want)) in frames.iter().zip(&wants).enumerate() {
        let (bare, had_flag) = strip_direction(line);
        flagged += had_flag as usize;
        let (t_us, iface, frame): (u64, &str, CanFrame) = parse_candump_log_line(bare)
            .unwrap_or_else(|e| panic!("line {}: `{line}`: {e}", i + 1));
        assert!(!iface.is_empty());
        assert!(t_us >= last_t, "line {}: timestamps go backwards", i + 1);
        last_t = t_us;
        // candump writes 3 hex digits for an 11-bit id, 8 for a 29-bit one.
        let id_text = bare.rsplit_once(' ').map(|(_, f)| f).unwrap_or(bare);
        assert_eq!(
            id_text.find('#'),
            Some(3),
            "line {}: `{line}` is not an 11-bit id",
            i + 1
        );
        let want_msg =
            expected(want).unwrap_or_else(|e| panic!("expectation {}: `{want}`: {e}", i + 1));
        let got = decode_bus(&frame)
            .unwrap_or_else(|e| panic!("line {}: `{line}` does not decode: {e}", i + 1));
        assert_eq!(
            got,
            want_msg,
            "line {}: `{line}` vs expectation `{want}`",
            i + 1
        );
        let re: CanFrame = encode_bus(&want_msg).unwrap();
        assert_eq!(
            re,
            frame,
            "line {}: Rust encodes `{want}` to other bytes than the bridge",
            i + 1
        );
    }
    println!(
        "decoded {} bridge frames from {} ({} with python-can's direction flag)",
        frames.len(),
        log_path.display(),
        flagged
    );
}

#[test]
fn expectation_parser_rejects_what_it_cannot_check() {
    assert!(expected("Fw_Teleop_Velocity vx=40 vy=0 omega=0").is_err());
    assert!(expected("Fw_Status state=2").is_err());
    assert!(expected("Fw_Set_Mode mode=7").is_err());
    assert!(expected("Axis9_Estop").is_err());
    assert_eq!(
        strip_direction("(1.000000) vcan0 102# T"),
        ("(1.000000) vcan0 102#", true)
    );
    assert_eq!(
        strip_direction("(1.000000) vcan0 102#"),
        ("(1.000000) vcan0 102#", false)
    );
}
