//! `omnidrive teleop` (alias `drive`): operator commands to the firmware over CAN —
//! `Fw_Arm`, `Fw_Disarm`, `Fw_Clear_Fault`, `Fw_Set_Mode`, `Fw_Teleop_Action`,
//! `Fw_Teleop_Step`, `Fw_Teleop_Velocity`, `Fw_Estop` — from a script (`--script`,
//! for tests and automation) or typed one command per line on stdin.
//!
//! The firmware's decision deadman zeroes the wheels when commands stop coming, so a
//! held direction must be resent (`repeat`); `estop` latches until `clear` + `arm`.

use std::io::BufRead;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use omnidrive_firmware::transport::Transport;
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::firmware::{self, FwMessage, Mode, TeleopVelocity};
use thiserror::Error;

use crate::bus;

mod keys;

/// Arguments of `omnidrive teleop`.
#[derive(Args, Debug)]
#[command(
    after_help = "Commands (comma-separated in --script, one per line on stdin):
  arm | disarm | clear | estop | mode teleop | mode auto
  0 | 1 | 2 | 3 | stop      discrete action: 0 +x, 1 -x, 2 +y, 3 -y, stop = 4
  w a s d                   same as 2 1 3 0 (north/west/south/east)
  step DX DY                continuous ground-frame step, metres (|d| <= 0.1)
  vel VX VY OMEGA           body velocity, m/s and rad/s
  wait MS                   pause
  repeat N CMD              send CMD N times, one control period apart

Examples:
  omnidrive teleop --can vcan0 --script \"arm,mode teleop,0,0,2,stop\"
  omnidrive drive --can vcan0                      # type commands, Enter to send
  omnidrive drive --can vcan0 --keys               # single keys: w a s d, space stop, e E-STOP, q quit
  omnidrive teleop --can fake --script \"arm,estop\" --log-out sent.log"
)]
pub struct TeleopArgs {
    /// CAN interface (vcan0, can0; `fake` = in-process bus).
    #[arg(long)]
    pub can: String,
    /// Non-interactive: comma-separated commands.
    #[arg(long)]
    pub script: Option<String>,
    /// Also write every frame sent to this `candump -L` log.
    #[arg(long)]
    pub log_out: Option<PathBuf>,
    /// Delay between scripted commands, ms (the firmware's control period is 10 ms).
    #[arg(long, default_value_t = 10)]
    pub period_ms: u64,
    /// Single-key driving in a raw terminal: w a s d / arrows step, space stop, r arm,
    /// t teleop mode, c clear fault, e or Esc E-STOP, q quit.
    #[arg(long, conflicts_with = "script")]
    pub keys: bool,
}

/// One operator command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TeleopCmd {
    /// Send this firmware message.
    Send(FwMessage),
    /// Pause.
    Wait(Duration),
    /// Send a message `n` times, one period apart.
    Repeat(u32, FwMessage),
}

/// Why a command was not understood.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum TeleopError {
    /// Unknown word.
    #[error("unknown command {0:?} (see `omnidrive teleop --help` for the list)")]
    Unknown(String),
    /// Wrong or missing argument.
    #[error("{cmd}: {what}")]
    BadArg {
        /// The command.
        cmd: String,
        /// What is wrong.
        what: String,
    },
}

fn num<T: std::str::FromStr>(cmd: &str, s: Option<&str>, what: &str) -> Result<T, TeleopError> {
    let bad = || TeleopError::BadArg {
        cmd: cmd.into(),
        what: format!("expected {what}"),
    };
    s.ok_or_else(bad)?.parse().map_err(|_| bad())
}

fn finite(cmd: &str, v: f32, lim: f32, what: &str) -> Result<f32, TeleopError> {
    if v.is_finite() && v.abs() <= lim {
        Ok(v)
    } else {
        Err(TeleopError::BadArg {
            cmd: cmd.into(),
            what: format!("{what} must be finite and within ±{lim}, got {v}"),
        })
    }
}

/// Parses one command (see the `--help` list).
pub fn parse_command(text: &str) -> Result<TeleopCmd, TeleopError> {
    let mut it = text.split_whitespace();
    let Some(w) = it.next() else {
        return Err(TeleopError::Unknown(String::new()));
    };
    let w = w.to_ascii_lowercase();
    let send = |m| Ok(TeleopCmd::Send(m));
    let out = match w.as_str() {
        "arm" => send(FwMessage::Arm),
        "disarm" => send(FwMessage::Disarm),
        "clear" => send(FwMessage::ClearFault),
        "estop" | "e" => send(FwMessage::Estop),
        "mode" => match it.next() {
            Some("teleop") => send(FwMessage::SetMode(Mode::Teleop)),
            Some("auto") => send(FwMessage::SetMode(Mode::Auto)),
            _ => Err(TeleopError::BadArg {
                cmd: w.clone(),
                what: "expected `teleop` or `auto`".into(),
            }),
        },
        "0" | "1" | "2" | "3" | "4" => send(FwMessage::TeleopAction(w.as_bytes()[0] - b'0')),
        "stop" => send(FwMessage::TeleopAction(firmware::MAX_ACTION)),
        "d" => send(FwMessage::TeleopAction(0)),
        "a" => send(FwMessage::TeleopAction(1)),
        "w" => send(FwMessage::TeleopAction(2)),
        "s" => send(FwMessage::TeleopAction(3)),
        "step" => {
            let dx = finite(&w, num(&w, it.next(), "DX DY in metres")?, 0.1, "DX")?;
            let dy = finite(&w, num(&w, it.next(), "DX DY in metres")?, 0.1, "DY")?;
            send(FwMessage::TeleopStep { dx, dy })
        }
        "vel" => {
            let what = "VX VY OMEGA (m/s, m/s, rad/s)";
            let mm = |v: f32| (v * 1000.0).round() as i16;
            let vx = finite(&w, num(&w, it.next(), what)?, 32.0, "VX")?;
            let vy = finite(&w, num(&w, it.next(), what)?, 32.0, "VY")?;
            let om = finite(&w, num(&w, it.next(), what)?, 32.0, "OMEGA")?;
            send(FwMessage::TeleopVelocity(TeleopVelocity {
                vx_mm_s: mm(vx),
                vy_mm_s: mm(vy),
                omega_mrad_s: mm(om),
            }))
        }
        "wait" => {
            let ms: u64 = num(&w, it.next(), "milliseconds")?;
            Ok(TeleopCmd::Wait(Duration::from_millis(ms)))
        }
        "repeat" => {
            let n: u32 = num(&w, it.next(), "a count and a command")?;
            let rest: Vec<&str> = it.by_ref().collect();
            match parse_command(&rest.join(" "))? {
                TeleopCmd::Send(m) => return Ok(TeleopCmd::Repeat(n, m)),
                _ => Err(TeleopError::BadArg {
                    cmd: w.clone(),
                    what: "can only repeat a command that sends a frame".into(),
                }),
            }
        }
        _ => Err(TeleopError::Unknown(text.trim().into())),
    }?;
    if let Some(extra) = it.next() {
        return Err(TeleopError::BadArg {
            cmd: w,
            what: format!("unexpected extra argument {extra:?}"),
        });
    }
    Ok(out)
}

/// Parses a whole `--script` (comma-separated); the error names the 1-based position.
pub fn parse_script(script: &str) -> anyhow::Result<Vec<TeleopCmd>> {
    script
        .split(',')
        .enumerate()
        .map(|(i, c)| parse_command(c).with_context(|| format!("--script item {}: {c:?}", i + 1)))
        .collect()
}

struct Sender {
    t: Box<dyn Transport + Send>,
    log: Option<bus::LogWriter>,
    iface: String,
    sent: u64,
    /// Raw terminal (`--keys`): lines end in `\r\n`.
    raw: bool,
}

impl Sender {
    fn send(&mut self, m: &FwMessage) -> anyhow::Result<()> {
        let f: CanFrame =
            firmware::encode(m).map_err(|e| anyhow::anyhow!("encoding {m:?}: {e}"))?;
        self.t
            .send(&f)
            .with_context(|| format!("sending {f} on {}", self.iface))?;
        let now = bus::epoch_us();
        if let Some(l) = self.log.as_mut() {
            l.write(now, &f)?;
        }
        self.sent += 1;
        let line = crate::cmd_monitor::describe(now, &self.iface, &f).0;
        if self.raw {
            print!("{line}\r\n");
        } else {
            println!("{line}");
        }
        Ok(())
    }

    fn run(&mut self, c: &TeleopCmd, period: Duration) -> anyhow::Result<()> {
        match c {
            TeleopCmd::Send(m) => self.send(m),
            TeleopCmd::Wait(d) => {
                std::thread::sleep(*d);
                Ok(())
            }
            TeleopCmd::Repeat(n, m) => {
                for _ in 0..*n {
                    self.send(m)?;
                    std::thread::sleep(period);
                }
                Ok(())
            }
        }
    }
}

/// Runs `omnidrive teleop`.
pub fn teleop(a: &TeleopArgs) -> anyhow::Result<()> {
    // Parse the whole script before touching the bus: a typo must not half-run it.
    let script = a.script.as_deref().map(parse_script).transpose()?;
    let t = bus::open(&a.can)?;
    let log = a
        .log_out
        .as_deref()
        .map(|p| bus::LogWriter::create(p, &a.can))
        .transpose()?;
    let mut s = Sender {
        t,
        log,
        iface: a.can.clone(),
        sent: 0,
        raw: a.keys,
    };
    let period = Duration::from_millis(a.period_ms);
    match script {
        Some(cmds) => {
            for c in &cmds {
                s.run(c, period)?;
                std::thread::sleep(period);
            }
        }
        None if a.keys => {
            let r = keys::run(|m| s.send(m));
            // Leaving the operator seat (also after an error): stop the robot.
            s.send(&FwMessage::TeleopAction(firmware::MAX_ACTION))?;
            r?;
        }
        None => {
            eprintln!(
                "teleop on {}: type a command and Enter (`estop` to stop, Ctrl-D to quit)",
                a.can
            );
            for line in std::io::stdin().lock().lines() {
                let line = line.context("reading stdin")?;
                if line.trim().is_empty() {
                    continue;
                }
                match parse_command(&line) {
                    Ok(c) => s.run(&c, period)?,
                    Err(e) => eprintln!("{e}"),
                }
            }
            // Leaving the operator seat: stop the robot.
            s.send(&FwMessage::TeleopAction(firmware::MAX_ACTION))?;
        }
    }
    if let Some(l) = s.log.as_mut() {
        l.flush()?;
    }
    eprintln!("{} frames sent on {}", s.sent, a.can);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_command_set() {
        assert_eq!(parse_command("arm"), Ok(TeleopCmd::Send(FwMessage::Arm)));
        assert_eq!(
            parse_command(" mode teleop "),
            Ok(TeleopCmd::Send(FwMessage::SetMode(Mode::Teleop)))
        );
        assert_eq!(
            parse_command("stop"),
            Ok(TeleopCmd::Send(FwMessage::TeleopAction(4)))
        );
        assert_eq!(
            parse_command("w"),
            Ok(TeleopCmd::Send(FwMessage::TeleopAction(2)))
        );
        assert_eq!(
            parse_command("vel 0.1 -0.2 0.5"),
            Ok(TeleopCmd::Send(FwMessage::TeleopVelocity(TeleopVelocity {
                vx_mm_s: 100,
                vy_mm_s: -200,
                omega_mrad_s: 500
            })))
        );
        assert_eq!(
            parse_command("repeat 3 0"),
            Ok(TeleopCmd::Repeat(3, FwMessage::TeleopAction(0)))
        );
        assert!(matches!(
            parse_command("step 0.5 0"),
            Err(TeleopError::BadArg { .. })
        ));
        assert!(matches!(
            parse_command("step nan 0"),
            Err(TeleopError::BadArg { .. })
        ));
        assert!(matches!(parse_command("fly"), Err(TeleopError::Unknown(_))));
        assert!(matches!(
            parse_command("arm now"),
            Err(TeleopError::BadArg { .. })
        ));
    }
}
