//! Loopback: the safety supervisor arms three virtual ODrives (factory defaults: the
//! watchdog is configured and read back over SDO first) on a mock clock, then drives the
//! README's worked example — action 0 at 0.25 m/s, robot facing north — and prints the
//! `Set_Input_Vel` frames of the first Running tick as `candump -L` lines. No bus and no
//! threads: the supervisor a microcontroller build runs, on a PC.
//!
//! ```text
//! cargo run -p omnidrive-wheel-control --example supervisor_loopback
//! ```
//!
//! `tests/readme_example.rs` runs [`run`] and compares its frames with the README's.

use omnidrive_virtual_odrive::VirtualAxes;
use omnidrive_wheel_control::cansimple::{self, Message};
use omnidrive_wheel_control::geometry::RobotGeometry;
use omnidrive_wheel_control::kinematics::{BodyVelocity, Kinematics};
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::frame::write_candump_log_line;
use omnidrive_wheel_control::supervisor::{FrameBuf, State, Supervisor, SupervisorConfig, TickBuf};
use omnidrive_wheel_control::time::{Clock, Duration, ManualClock};

/// The control period.
const TICK: Duration = Duration::from_millis(10);

/// Arms, commands the worked example, and returns the first Running tick's
/// `Set_Input_Vel` frames as `candump -L` lines (virtual time, interface `vcan0`).
pub fn run() -> Result<Vec<String>, String> {
    let geometry = RobotGeometry::rl_srl_omnirobot();
    let kin = Kinematics::new(&geometry).map_err(|e| format!("geometry: {e:?}"))?;
    let cfg = SupervisorConfig {
        nodes: geometry.node_ids(),
        ..SupervisorConfig::default()
    };
    let mut sup = Supervisor::new(cfg).map_err(|e| format!("supervisor config: {e:?}"))?;
    let mut axes = VirtualAxes::on_nodes(geometry.node_ids(), |p| p).ok_or("node ids above 7")?;
    let clock = ManualClock::default();

    // One tick: the nodes advance and talk, the supervisor hears them, ticks, and its
    // frames reach the nodes (whose answers it hears at once).
    let tick = |sup: &mut Supervisor, axes: &mut VirtualAxes| -> Result<TickBuf<CanFrame>, String> {
        clock.advance(TICK);
        let now = clock.now();
        let mut heard: Vec<CanFrame> = Vec::new();
        axes.advance(now.total_micros(), &mut |f| heard.push(f));
        let mut out: TickBuf<CanFrame> = FrameBuf::new();
        for f in &heard {
            sup.on_frame(now, f);
        }
        sup.tick(now, &mut out).map_err(|e| format!("tick: {e:?}"))?;
        let mut answers = Vec::new();
        for f in out.iter() {
            axes.receive(now.total_micros(), f, &mut |a| answers.push(a));
        }
        for f in &answers {
            sup.on_frame(now, f);
        }
        Ok(out)
    };

    sup.arm(clock.now()).map_err(|e| format!("arm: {e:?}"))?;
    while sup.state() == State::Arming {
        tick(&mut sup, &mut axes)?;
    }
    if sup.state() != State::Running {
        return Err(format!("not Running after arming: {:?}", sup.state()));
    }
    let motor = kin.wheel_to_motor(kin.wheel_speeds(BodyVelocity::new(0.25, 0.0, 0.0)));
    sup.set_wheel_setpoints(clock.now(), motor.0).map_err(|e| format!("setpoints: {e:?}"))?;
    let out = tick(&mut sup, &mut axes)?;
    let mut lines = Vec::new();
    for f in out.iter() {
        if let Ok((_, Message::SetInputVel { .. })) = cansimple::decode(f) {
            let mut line = String::new();
            write_candump_log_line(&mut line, clock.now().total_micros(), "vcan0", f)
                .map_err(|e| e.to_string())?;
            lines.push(line);
        }
    }
    Ok(lines)
}

#[allow(dead_code)] // a module of the README test too, which has its own main
fn main() {
    match run() {
        Ok(lines) => lines.iter().for_each(|l| println!("{l}")),
        Err(e) => {
            eprintln!("supervisor_loopback: {e}");
            std::process::exit(1);
        }
    }
}
