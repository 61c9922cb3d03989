//! One arm → Running → e-stop sequence of the safety supervisor against the three
//! virtual ODrives, in virtual time, every frame on the bus printed.
//!
//! The nodes start as a real ODrive 0.6 does (watchdog off, 2 rev/s velocity limit), so
//! the arming configures and reads back their watchdogs over RxSdo first. After a host
//! `Fw_Estop` the next tick must send the stop burst (Estop, zero velocity, IDLE to every
//! node) and every node must end IDLE.
use core::fmt;

use omnidrive_virtual_odrive::VirtualAxes;
use omnidrive_virtual_odrive::cansimple::{self, AxisState};
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::firmware::{self, FwMessage};
use omnidrive_wheel_control::supervisor::{FrameBuf, State, Supervisor, SupervisorConfig, TickBuf};
use omnidrive_wheel_control::time::Instant;

use crate::outln;
use crate::platform::Hex;

/// The control tick (100 Hz).
pub const TICK_US: u64 = 10_000;
/// The wheels' node ids.
pub const NODES: [u8; 3] = [0, 1, 2];
/// Wheel speeds commanded while Running (rev/s, within the factory velocity limit).
pub const SETPOINT: [f32; 3] = [0.5, -0.25, -0.25];

/// What went wrong in the sequence.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// The supervisor or the nodes refused their configuration.
    Setup(&'static str),
    /// Running was not reached within the arming timeout.
    NotRunning(State),
    /// More frames in one tick than the buffers hold.
    Overflow,
    /// The e-stop did not end with every node IDLE and the supervisor latched.
    NotStopped(State),
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Setup(what) => write!(f, "setup refused: {what}"),
            Error::NotRunning(s) => write!(f, "not Running within the arming timeout (state {s:?})"),
            Error::Overflow => f.write_str("a tick produced more frames than the buffers hold"),
            Error::NotStopped(s) => write!(f, "after the e-stop: state {s:?}, not every node IDLE"),
        }
    }
}

/// Frames the nodes answer with in one tick (heartbeats, encoder estimates, replies).
type Answers = heapless::Vec<CanFrame, 64>;

struct Rig {
    sup: Supervisor,
    axes: VirtualAxes,
    now: u64,
    frames: u32,
}

impl Rig {
    fn print(&mut self, dir: &str, f: &CanFrame) {
        use embedded_can::Frame as _;
        self.frames += 1;
        let id = match f.id() {
            embedded_can::Id::Standard(s) => u32::from(s.as_raw()),
            embedded_can::Id::Extended(e) => e.as_raw(),
        };
        match cansimple::decode(f) {
            Ok((node, m)) => outln!("{:>8} {dir} {id:03X}#{} node {} {m:?}", self.now, Hex(f.data()), node.get()),
            Err(_) => match firmware::decode(f) {
                Ok(m) => outln!("{:>8} {dir} {id:03X}#{} firmware {m:?}", self.now, Hex(f.data())),
                Err(_) => outln!("{:>8} {dir} {id:03X}#{}", self.now, Hex(f.data())),
            },
        }
    }

    /// One tick: the nodes advance, the supervisor hears them and ticks, its frames reach
    /// the nodes, their answers come back.
    fn step(&mut self) -> Result<(), Error> {
        self.now += TICK_US;
        let mut heard = Answers::new();
        let mut overflow = false;
        self.axes.advance(self.now, &mut |f| overflow |= heard.push(f).is_err());
        for f in &heard {
            self.print("rx", f);
            self.sup.on_frame(Instant::from_micros(self.now), f);
        }
        let mut out: TickBuf<CanFrame> = FrameBuf::new();
        self.sup.tick(Instant::from_micros(self.now), &mut out).map_err(|_| Error::Overflow)?;
        let mut answers = Answers::new();
        for f in out.iter() {
            self.print("tx", f);
            self.axes.receive(self.now, f, &mut |a| overflow |= answers.push(a).is_err());
        }
        for f in &answers {
            self.print("rx", f);
            self.sup.on_frame(Instant::from_micros(self.now), f);
        }
        if overflow { Err(Error::Overflow) } else { Ok(()) }
    }
}

/// Runs the sequence; returns the number of frames on the bus.
pub fn run() -> Result<u32, Error> {
    let cfg = SupervisorConfig { nodes: NODES, ..SupervisorConfig::default() };
    let sup = Supervisor::new(cfg).map_err(|_| Error::Setup("supervisor config"))?;
    let axes = VirtualAxes::on_nodes(NODES, |p| p).ok_or(Error::Setup("node ids"))?;
    let mut rig = Rig { sup, axes, now: 0, frames: 0 };
    outln!("{:>8} arm", rig.now);
    rig.sup.arm(Instant::from_micros(rig.now)).map_err(|_| Error::Setup("arm refused while Disarmed"))?;
    while rig.sup.state() == State::Arming {
        rig.step()?;
    }
    if rig.sup.state() != State::Running {
        return Err(Error::NotRunning(rig.sup.state()));
    }
    outln!("{:>8} Running (watchdog verified: {})", rig.now, rig.sup.watchdog_verified());
    rig.sup.set_wheel_setpoints(Instant::from_micros(rig.now), SETPOINT).map_err(|_| Error::Setup("setpoint refused"))?;
    for _ in 0..3 {
        rig.step()?;
    }
    let estop: CanFrame = firmware::encode(&FwMessage::Estop).map_err(|_| Error::Setup("e-stop frame"))?;
    rig.print("host", &estop);
    rig.sup.on_frame(Instant::from_micros(rig.now), &estop);
    // the stop burst goes out on the next tick; two heartbeat periods show the nodes IDLE
    for _ in 0..20 {
        rig.step()?;
    }
    let idle = (0..3).all(|i| rig.axes.axis(i).state == AxisState::IDLE && rig.axes.axis(i).setpoint == 0.0);
    outln!("{:>8} {:?}, every node IDLE: {idle}", rig.now, rig.sup.state());
    if !(idle && rig.sup.state().is_latched()) {
        return Err(Error::NotStopped(rig.sup.state()));
    }
    Ok(rig.frames)
}
