//! The operator subcommands run as the built binary: `--help`, `monitor --log`,
//! `teleop --script`, `flash` into a temp root, and the error on a kernel without CAN.

mod common;

use common::{omnidrive, text};

use std::path::Path;
use std::process::Command;

use omnidrive_wheel_control::cansimple::{self, AxisState, Heartbeat, Message, NodeId};
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::firmware::{self, FwMessage, Mode, TimeSync};
use omnidrive_wheel_control::protocol::frame::{parse_candump_log_line, write_candump_log_line};



#[test]
fn help_lists_the_operator_commands_with_examples() {
    let out = omnidrive(&["--help"]);
    assert!(out.status.success());
    let h = text(&out.stdout);
    for c in ["monitor", "record", "replay", "flash", "teleop"] {
        assert!(h.contains(c), "{c} missing from --help:\n{h}");
    }
    for c in ["monitor", "record", "replay", "flash", "teleop", "drive"] {
        let out = omnidrive(&[c, "--help"]);
        assert!(out.status.success(), "{c} --help");
        let h = text(&out.stdout);
        assert!(h.contains("Examples:"), "{c} --help has no examples:\n{h}");
        assert!(h.contains("omnidrive "), "{c}");
    }
}

fn line(t_us: u64, f: &CanFrame) -> String {
    let mut s = String::new();
    write_candump_log_line(&mut s, t_us, "vcan0", f).unwrap();
    s
}

#[test]
fn monitor_decodes_a_log_with_dbc_names_and_signals() {
    let dir = common::tmpdir("cli-monitor");
    let n1 = NodeId::new(1).unwrap();
    let frames: Vec<(CanFrame, &str)> = vec![
        (
            cansimple::encode(
                n1,
                &Message::SetInputVel {
                    vel: -2.5,
                    torque_ff: 0.25,
                },
            )
            .unwrap(),
            "Axis1_Set_Input_Vel Input_Vel=-2.5rev/s Input_Torque_FF=0.25Nm",
        ),
        (
            cansimple::encode(
                NodeId::new(2).unwrap(),
                &Message::Heartbeat(Heartbeat {
                    axis_error: 0x0100_0000,
                    axis_state: 1,
                    procedure_result: 0,
                    trajectory_done: false,
                }),
            )
            .unwrap(),
            "Axis2_Heartbeat Axis_Error=0x01000000 Axis_State=1",
        ),
        (
            cansimple::encode(n1, &Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL)).unwrap(),
            "Axis1_Set_Axis_State Axis_Requested_State=8",
        ),
        (
            firmware::encode(&FwMessage::TimeSync(TimeSync {
                time_us: 1_230_000,
                tick: 123,
            }))
            .unwrap(),
            "Fw_Time_Sync Time_Us=1230000us Tick=123",
        ),
        (
            firmware::encode(&FwMessage::SetMode(Mode::Teleop)).unwrap(),
            "Fw_Set_Mode Mode=1",
        ),
        (
            CanFrame::parse_candump("02D#0000").unwrap(),
            "REJECTED (WrongDlc)",
        ),
        (
            CanFrame::parse_candump("123#00").unwrap(),
            "REJECTED (UnknownNode)",
        ),
    ];
    let log: String = frames
        .iter()
        .enumerate()
        .map(|(i, (f, _))| line(1_000_000 + i as u64 * 10_000, f) + "\n")
        .collect();
    let p = dir.join("run.log");
    std::fs::write(&p, log).unwrap();
    let out = omnidrive(&["monitor", "--log", p.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), frames.len(), "{stdout}");
    for (l, (f, want)) in lines.iter().zip(&frames) {
        assert!(l.contains(&f.to_string()), "{l}");
        assert!(l.contains(want), "{l:?} lacks {want:?}");
        // The candump part of each line parses back to the frame.
        let cand = l.split_whitespace().take(3).collect::<Vec<_>>().join(" ");
        let (_, _, back) = parse_candump_log_line(&cand).unwrap();
        assert_eq!(back, *f);
    }
    assert!(
        text(&out.stderr).contains("7 frames decoded"),
        "{}",
        text(&out.stderr)
    );
    assert!(text(&out.stderr).contains("2 rejected"));

    let out = omnidrive(&[
        "monitor",
        "--log",
        p.to_str().unwrap(),
        "--only",
        "Set_Axis",
    ]);
    assert_eq!(text(&out.stdout).lines().count(), 1);

    // A malformed line is reported with its number, not a panic.
    std::fs::write(&p, line(0, &frames[0].0) + "\n(1.000000) vcan0 02D#ZZ\n").unwrap();
    let out = omnidrive(&["monitor", "--log", p.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let e = text(&out.stderr);
    assert!(
        e.contains("run.log:2") && e.contains("pairs of hex digits"),
        "{e}"
    );
    assert!(!e.contains("panicked"));
}

#[test]
fn live_bus_on_a_kernel_without_can_is_a_clear_error() {
    let has_can = std::fs::read_to_string("/proc/net/protocols")
        .map(|s| s.lines().any(|l| l.starts_with("CAN")))
        .unwrap_or(false);
    let out = omnidrive(&["monitor", "--can", "vcan0", "--duration-s", "0.2"]);
    let e = text(&out.stderr);
    assert!(!e.contains("panicked"), "{e}");
    if !has_can {
        assert_eq!(out.status.code(), Some(1), "{e}");
        assert!(
            e.contains("AF_CAN not supported") && e.contains("run-in-vm"),
            "{e}"
        );
    }
    let out = omnidrive(&["teleop", "--can", "no-such-can9", "--script", "arm"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("no-such-can9"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn teleop_script_sends_the_host_commands_in_order() {
    let dir = common::tmpdir("cli-teleop");
    let log = dir.join("sent.log");
    let out = omnidrive(&[
        "teleop",
        "--can",
        "fake",
        "--period-ms",
        "0",
        "--log-out",
        log.to_str().unwrap(),
        "--script",
        "arm,mode teleop,0,0,2,stop,vel 0.1 0 -0.5,repeat 2 w,estop",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let got: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| parse_candump_log_line(l).unwrap().2.to_string())
        .collect();
    assert_eq!(
        got,
        [
            "102#",
            "105#01",
            "106#00",
            "106#00",
            "106#02",
            "106#04",
            "108#640000000CFE",
            "106#02",
            "106#02",
            "100#"
        ]
    );
    assert_eq!(text(&out.stdout).lines().count(), 10);
    assert!(text(&out.stdout).contains("Fw_Teleop_Velocity Vx=0.1m/s Vy=0m/s Omega=-0.5rad/s"));

    // A bad item refuses the whole script before anything is sent.
    let log2 = dir.join("none.log");
    let out = omnidrive(&[
        "drive",
        "--can",
        "fake",
        "--log-out",
        log2.to_str().unwrap(),
        "--script",
        "arm,fly,0",
    ]);
    common::assert_refused(&out, "--script item 2");
    assert!(!log2.exists());
}

fn sha(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap()
}

#[test]
fn flash_installs_verifies_keeps_prev_and_refuses_a_corrupt_model() {
    let dir = common::tmpdir("cli-flash");
    let root = dir.join("root");
    let model = dir.join("model.odm");
    std::fs::write(&model, common::colour_model()).unwrap();
    let cfg = common::write_config(&dir, 32, 24);
    let fw = env!("CARGO_BIN_EXE_omnidrive"); // any ELF executable stands in for the firmware
    let flash = |model: &Path, cfg: &Path| {
        omnidrive(&[
            "flash",
            "--target-root",
            root.to_str().unwrap(),
            "--firmware",
            fw,
            "--model",
            model.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
        ])
    };
    let out = flash(&model, &cfg);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let cur = root.join("opt/omnidrive/current");
    assert_eq!(sha(&cur.join("model.odm")), sha(&model));
    assert_eq!(sha(&cur.join("firmware.toml")), sha(&cfg));
    assert_eq!(sha(&cur.join("omnidrive-firmware")), sha(Path::new(fw)));
    let manifest = std::fs::read_to_string(cur.join("MANIFEST.sha256")).unwrap();
    assert_eq!(manifest.lines().count(), 3);
    assert!(manifest.lines().all(|l| l.len() == 64 + 2 + l[66..].len()));
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(cur.join("omnidrive-firmware"))
        .unwrap()
        .permissions()
        .mode();
    assert_eq!(mode & 0o777, 0o755);
    assert!(!root.join("opt/omnidrive/current.prev").exists());
    // The installed config loads where the firmware reads it and names the bundled model.
    let c = omnidrive_firmware::config::Config::load(&cur.join("firmware.toml")).unwrap();
    assert_eq!(c.policy.model, cur.join("model.odm"));

    // Re-flash with a changed config: the old bundle becomes current.prev.
    let cfg2 = dir.join("firmware2.toml");
    let t = std::fs::read_to_string(&cfg)
        .unwrap()
        .replacen("period_ms = 100", "period_ms = 50", 1);
    assert_ne!(t, std::fs::read_to_string(&cfg).unwrap());
    std::fs::write(&cfg2, t).unwrap();
    let out = flash(&model, &cfg2);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("previous bundle kept"));
    assert_eq!(sha(&cur.join("firmware.toml")), sha(&cfg2));
    let prev = root.join("opt/omnidrive/current.prev");
    assert_eq!(sha(&prev.join("firmware.toml")), sha(&cfg));

    // A corrupt model is refused; both bundles stay as they were.
    let mut bad = common::colour_model();
    let mid = bad.len() / 2;
    bad[mid] ^= 0x40;
    let bad_model = dir.join("bad.odm");
    std::fs::write(&bad_model, &bad).unwrap();
    let out = flash(&bad_model, &cfg);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("model refused"),
        "{}",
        text(&out.stderr)
    );
    assert_eq!(sha(&cur.join("model.odm")), sha(&model));
    assert_eq!(sha(&cur.join("firmware.toml")), sha(&cfg2));
    assert_eq!(sha(&prev.join("firmware.toml")), sha(&cfg));
    assert!(!root.join("opt/omnidrive/.incoming").exists());

    // A config pointing elsewhere, or a non-ELF firmware, is refused too.
    let cfg3 = dir.join("other.toml");
    std::fs::write(
        &cfg3,
        std::fs::read_to_string(&cfg).unwrap().replacen(
            "model = \"model.odm\"",
            "model = \"/x/y.odm\"",
            1,
        ),
    )
    .unwrap();
    let out = flash(&model, &cfg3);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("policy.model"),
        "{}",
        text(&out.stderr)
    );
    let out = omnidrive(&[
        "flash",
        "--target-root",
        root.to_str().unwrap(),
        "--firmware",
        cfg.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert!(
        text(&out.stderr).contains("not an ELF"),
        "{}",
        text(&out.stderr)
    );
    assert_eq!(sha(&cur.join("firmware.toml")), sha(&cfg2));
}

#[test]
fn flash_over_ssh_dry_run_prints_the_commands_and_changes_nothing() {
    let dir = common::tmpdir("cli-flash-ssh");
    let model = dir.join("model.odm");
    std::fs::write(&model, common::colour_model()).unwrap();
    let cfg = common::write_config(&dir, 32, 24);
    let out = omnidrive(&[
        "flash",
        "--ssh",
        "pi@robot.local",
        "--target-root",
        "/",
        "--firmware",
        env!("CARGO_BIN_EXE_omnidrive"),
        "--model",
        model.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--dry-run",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let s = text(&out.stdout);
    let cmds: Vec<&str> = s.lines().filter(|l| l.starts_with("'s")).collect();
    assert_eq!(cmds.len(), 4, "{s}");
    // first the robot's CPU, then the install
    assert!(cmds[0].starts_with("'ssh' 'pi@robot.local' 'uname -m'") && cmds[0].contains("x86_64"), "{s}");
    let cmds = &cmds[1..];
    assert!(cmds[0].starts_with("'ssh' 'pi@robot.local'") && cmds[0].contains("mkdir -p"));
    assert!(
        cmds[1].starts_with("'scp'")
            && cmds[1].contains("'pi@robot.local:/opt/omnidrive/.incoming/'")
    );
    assert!(cmds[1].contains("MANIFEST.sha256") && cmds[1].contains("model.odm"));
    assert!(cmds[2].contains("sha256sum -c") && cmds[2].contains("mv current current.prev"));
    assert!(cmds[2].contains("mv .incoming current"));
}

/// A 64-byte ELF64 executable header for `machine` (EM_X86_64 62, EM_AARCH64 183): the
/// part of a root's `bin/sh` that `flash` reads.
fn elf_header(machine: u16) -> Vec<u8> {
    let mut h = vec![0u8; 64];
    h[..4].copy_from_slice(b"\x7fELF");
    h[4] = 2; // ELFCLASS64
    h[5] = 1; // little-endian
    h[6] = 1;
    h[16..18].copy_from_slice(&2u16.to_le_bytes());
    h[18..20].copy_from_slice(&machine.to_le_bytes());
    h[20..24].copy_from_slice(&1u32.to_le_bytes());
    h[52..54].copy_from_slice(&64u16.to_le_bytes());
    h
}

#[test]
fn flash_refuses_a_firmware_for_another_cpu_than_the_robot_or_target() {
    let dir = common::tmpdir("cli-flash-arch");
    let model = dir.join("model.odm");
    std::fs::write(&model, common::colour_model()).unwrap();
    let cfg = common::write_config(&dir, 32, 24);
    let x86_fw = env!("CARGO_BIN_EXE_omnidrive"); // this test's own x86_64 ELF
    let flash = |root: &Path, extra: &[&str]| {
        let mut args = vec!["flash", "--target-root", root.to_str().unwrap(), "--model", model.to_str().unwrap()];
        args.extend_from_slice(&["--config", cfg.to_str().unwrap()]);
        args.extend_from_slice(extra);
        omnidrive(&args)
    };
    // An aarch64 robot root (a Raspberry Pi SD card): bin/sh -> /usr/bin/dash, an AArch64 ELF.
    let pi = dir.join("pi-root");
    std::fs::create_dir_all(pi.join("usr/bin")).unwrap();
    std::fs::create_dir_all(pi.join("bin")).unwrap();
    std::fs::write(pi.join("usr/bin/dash"), elf_header(183)).unwrap();
    std::os::unix::fs::symlink("/usr/bin/dash", pi.join("bin/sh")).unwrap();
    for extra in [&["--firmware", x86_fw][..], &["--firmware", x86_fw, "--dry-run"][..]] {
        let out = flash(&pi, extra);
        let err = text(&out.stderr);
        assert!(!out.status.success());
        assert!(err.contains("x86_64 binary") && err.contains("is aarch64"), "{err}");
        assert!(err.contains("scripts/cross-build aarch64-unknown-linux-gnu"), "{err}");
        assert!(err.contains("usr/bin/dash"), "names what it compared with: {err}");
    }
    assert!(!pi.join("opt").exists(), "nothing may be written on a refusal");
    // --target that disagrees with the firmware, on a root with nothing to compare
    let empty = dir.join("empty-root");
    let out = flash(&empty, &["--firmware", x86_fw, "--target", "aarch64-unknown-linux-gnu"]);
    let err = text(&out.stderr);
    assert!(!out.status.success() && err.contains("--target aarch64-unknown-linux-gnu is aarch64"), "{err}");
    assert!(!empty.join("opt").exists());
    // --target without a cross-built firmware: where it looked and how to build one
    let out = Command::new(x86_fw)
        .args(["flash", "--target-root", empty.to_str().unwrap(), "--target", "aarch64-unknown-linux-gnu"])
        .args(["--model", model.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
        .env("CARGO_TARGET_DIR", dir.join("no-builds"))
        .output()
        .unwrap();
    let err = text(&out.stderr);
    assert!(!out.status.success() && err.contains("run `scripts/cross-build aarch64-unknown-linux-gnu`"), "{err}");
    let out = flash(&empty, &["--firmware", x86_fw, "--target", "sparc64-sun-solaris"]);
    assert!(text(&out.stderr).contains("unknown CPU"), "{}", text(&out.stderr));
    // The same CPU installs, and says what it compared.
    let pc = dir.join("pc-root");
    std::fs::create_dir_all(pc.join("bin")).unwrap();
    std::fs::write(pc.join("bin/sh"), elf_header(62)).unwrap();
    let out = flash(&pc, &["--firmware", x86_fw, "--target", "x86_64-unknown-linux-gnu"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("architecture: firmware x86_64, robot root x86_64"), "{}", text(&out.stdout));
    assert!(pc.join("opt/omnidrive/current/omnidrive-firmware").is_file());
}

/// `teleop --keys` in a real pseudo-terminal (util-linux `script` provides it): single
/// keys, no Enter, become frames; quitting sends STOP; without a terminal it refuses.
#[test]
fn teleop_keys_drive_from_single_keys_in_a_terminal() {
    use std::io::Write;
    use std::process::Stdio;
    if Command::new("script").arg("--version").output().is_err() {
        // cheap to check, and Debian's bsdutils has `script`: a failure under CI=true
        common::skip_or_fail("util-linux `script` is not installed (the pseudo-terminal helper)");
        return;
    }
    let dir = common::tmpdir("cli-keys");
    let log = dir.join("keys.log");
    let cmd = format!("{} teleop --can fake --keys --log-out {}", env!("CARGO_BIN_EXE_omnidrive"), log.display());
    let mut child = Command::new("script")
        .args(["-qfc", &cmd, "/dev/null"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("script");
    let mut stdin = child.stdin.take().unwrap();
    // Give the program time to enter raw mode, then type one key at a time.
    for k in ["", "d", "w", "\x1b[A", " ", "e", "q"] {
        std::thread::sleep(std::time::Duration::from_millis(if k.is_empty() { 1500 } else { 250 }));
        stdin.write_all(k.as_bytes()).unwrap();
        stdin.flush().unwrap();
    }
    let out = child.wait_with_output().expect("wait");
    assert!(out.status.success(), "{}{}", text(&out.stdout), text(&out.stderr));
    let got: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| parse_candump_log_line(l).unwrap().2.to_string())
        .collect();
    // d = +x, w = +y, arrow up = +y, space = stop, e = E-STOP, q = quit (stop).
    assert_eq!(got, ["106#00", "106#02", "106#02", "106#04", "100#", "106#04"]);

    let out = Command::new(env!("CARGO_BIN_EXE_omnidrive"))
        .args(["teleop", "--can", "fake", "--keys"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("--keys needs an interactive terminal"), "{}", text(&out.stderr));
}
