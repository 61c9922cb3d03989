//! A virtual ODrive axis speaking CANSimple (firmware 0.6), with virtual time (µs)
//! injected by the caller, so tests and lockstep HIL runs are deterministic.
//!
//! Behaviour modelled (what the firmware and its safety logic depend on):
//! * states IDLE (1) and CLOSED_LOOP_CONTROL (8); entering closed loop is refused
//!   while an axis error is active (the request is ignored, the axis stays IDLE);
//! * velocity control: the setpoint of `Set_Input_Vel` (rev/s, clamped to the
//!   velocity limit of `Set_Limits`) is followed with a first-order lag of time constant
//!   τ and an acceleration limit; in IDLE the wheel coasts to rest with the same lag;
//! * the encoder integrates the velocity; `Get_Encoder_Estimates` is sent at a fixed
//!   rate and answered on RTR; heartbeats at a fixed rate;
//! * watchdog: every frame addressed to the node feeds it; if it is not fed for its
//!   timeout while closed-loop, the axis disarms to IDLE with
//!   `WATCHDOG_TIMER_EXPIRED` (0x01000000);
//! * `Estop` disarms with `ESTOP_REQUESTED` (0x02000000); `Clear_Errors` clears all
//!   errors (the axis stays IDLE until `Set_Axis_State(8)`);
//! * fault injection: go silent, raise an axis error, drop every n-th received or sent
//!   frame, corrupt every n-th sent frame (one payload bit flipped).
use omnidrive_wheel_control::cansimple::{
    self, AXIS_ERROR_ESTOP_REQUESTED, AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, AxisState, ControlMode,
    Heartbeat, InputMode, Message, NodeId,
};
use omnidrive_wheel_control::protocol::CanFrame;

use crate::error::{SimError, SimResult};

/// Settings of one virtual axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdriveConfig {
    /// CANSimple node id.
    pub node: NodeId,
    /// Heartbeat period (µs), 1 000..=10 000 000.
    pub heartbeat_period_us: u64,
    /// Cyclic encoder-estimate period (µs); 0 = only on request.
    pub encoder_period_us: u64,
    /// Watchdog timeout (µs); 0 = disabled.
    pub watchdog_timeout_us: u64,
    /// Time constant of the velocity response (s).
    pub time_constant_s: f32,
    /// Acceleration limit (rev/s²).
    pub accel_limit: f32,
    /// Initial velocity limit (rev/s), changed by `Set_Limits`.
    pub vel_limit: f32,
    /// Internal integration step (µs).
    pub physics_step_us: u64,
}

impl OdriveConfig {
    /// Defaults: heartbeat 10 Hz, encoder 100 Hz, watchdog 100 ms, τ = 20 ms,
    /// 100 rev/s², 20 rev/s, 1 ms physics step.
    pub fn new(node: NodeId) -> OdriveConfig {
        OdriveConfig {
            node,
            heartbeat_period_us: 100_000,
            encoder_period_us: 10_000,
            watchdog_timeout_us: 100_000,
            time_constant_s: 0.02,
            accel_limit: 100.0,
            vel_limit: 20.0,
            physics_step_us: 1_000,
        }
    }
    /// Checks ranges.
    pub fn validate(&self) -> SimResult<()> {
        if !(1_000..=10_000_000).contains(&self.heartbeat_period_us) {
            return Err(SimError::range(
                "heartbeat_period_us",
                self.heartbeat_period_us,
                "1000..=10000000 µs",
            ));
        }
        if self.encoder_period_us != 0 && !(1_000..=10_000_000).contains(&self.encoder_period_us) {
            return Err(SimError::range(
                "encoder_period_us",
                self.encoder_period_us,
                "0 (off) or 1000..=10000000 µs",
            ));
        }
        if self.watchdog_timeout_us > 60_000_000 {
            return Err(SimError::range(
                "watchdog_timeout_us",
                self.watchdog_timeout_us,
                "0 (off) ..= 60 s",
            ));
        }
        if !(self.time_constant_s.is_finite()
            && self.time_constant_s > 0.0
            && self.time_constant_s <= 10.0)
        {
            return Err(SimError::range(
                "time_constant_s",
                self.time_constant_s,
                "(0, 10] s",
            ));
        }
        if !(self.accel_limit.is_finite() && self.accel_limit > 0.0) {
            return Err(SimError::range(
                "accel_limit",
                self.accel_limit,
                "> 0 rev/s²",
            ));
        }
        if !(self.vel_limit.is_finite() && self.vel_limit > 0.0) {
            return Err(SimError::range("vel_limit", self.vel_limit, "> 0 rev/s"));
        }
        if !(10..=100_000).contains(&self.physics_step_us) {
            return Err(SimError::range(
                "physics_step_us",
                self.physics_step_us,
                "10..=100000 µs",
            ));
        }
        Ok(())
    }
}

/// Injected faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Faults {
    /// Sends nothing at all (dead node), still reacts to commands.
    pub silent: bool,
    /// Drops every n-th received frame addressed to the node (0 = none).
    pub drop_rx_every: u32,
    /// Drops every n-th frame the node would send (0 = none).
    pub drop_tx_every: u32,
    /// Flips bit 0 of byte 0 of every n-th sent frame (0 = none).
    pub corrupt_tx_every: u32,
}

/// Counters for tests and reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OdriveStats {
    /// Frames for this node that were handled.
    pub rx: u64,
    /// Frames sent.
    pub tx: u64,
    /// Heartbeats sent.
    pub heartbeats: u64,
    /// Frames for this node that could not be decoded or had bad values.
    pub rejected: u64,
    /// Frames dropped by fault injection (rx + tx).
    pub dropped: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
}

/// One virtual axis.
#[derive(Debug, Clone)]
pub struct VirtualOdrive {
    cfg: OdriveConfig,
    state: AxisState,
    axis_error: u32,
    disarm_reason: u32,
    control_mode: ControlMode,
    input_mode: InputMode,
    setpoint: f32,
    vel: f32,
    pos: f32,
    vel_limit: f32,
    now_us: u64,
    last_feed_us: u64,
    next_heartbeat_us: u64,
    next_encoder_us: u64,
    faults: Faults,
    rx_count: u32,
    tx_count: u32,
    stats: OdriveStats,
}

impl VirtualOdrive {
    /// A powered-up axis in IDLE at virtual time `now_us`.
    pub fn new(cfg: OdriveConfig, now_us: u64) -> SimResult<VirtualOdrive> {
        cfg.validate()?;
        Ok(VirtualOdrive {
            cfg,
            state: AxisState::IDLE,
            axis_error: 0,
            disarm_reason: 0,
            control_mode: ControlMode::VELOCITY,
            input_mode: InputMode::PASSTHROUGH,
            setpoint: 0.0,
            vel: 0.0,
            pos: 0.0,
            vel_limit: cfg.vel_limit,
            now_us,
            last_feed_us: now_us,
            next_heartbeat_us: now_us + cfg.heartbeat_period_us,
            next_encoder_us: now_us + cfg.encoder_period_us,
            faults: Faults::default(),
            rx_count: 0,
            tx_count: 0,
            stats: OdriveStats::default(),
        })
    }

    /// Node id.
    pub fn node(&self) -> NodeId {
        self.cfg.node
    }
    /// Current axis state.
    pub fn state(&self) -> AxisState {
        self.state
    }
    /// Active axis error bits.
    pub fn axis_error(&self) -> u32 {
        self.axis_error
    }
    /// Motor velocity (rev/s).
    pub fn velocity(&self) -> f32 {
        self.vel
    }
    /// Motor position (rev).
    pub fn position(&self) -> f32 {
        self.pos
    }
    /// Counters.
    pub fn stats(&self) -> OdriveStats {
        self.stats
    }
    /// Sets the injected faults.
    pub fn set_faults(&mut self, f: Faults) {
        self.faults = f;
    }
    /// Raises axis error bits now (disarms to IDLE), like a motor or encoder fault.
    pub fn inject_axis_error(&mut self, bits: u32) {
        self.disarm(bits);
    }

    fn disarm(&mut self, bits: u32) {
        self.axis_error |= bits;
        self.disarm_reason = bits;
        self.state = AxisState::IDLE;
    }

    /// Advances the axis to `now_us` (dynamics in fixed physics steps, watchdog,
    /// cyclic messages); frames to send are passed to `out`.
    pub fn advance(&mut self, now_us: u64, out: &mut dyn FnMut(CanFrame)) {
        while self.now_us < now_us {
            let step = self.cfg.physics_step_us.min(now_us - self.now_us);
            self.integrate(step);
            self.now_us += step;
            if self.state == AxisState::CLOSED_LOOP_CONTROL
                && self.cfg.watchdog_timeout_us > 0
                && self.now_us - self.last_feed_us > self.cfg.watchdog_timeout_us
            {
                self.stats.watchdog_trips += 1;
                self.disarm(AXIS_ERROR_WATCHDOG_TIMER_EXPIRED);
            }
            if self.now_us >= self.next_heartbeat_us {
                self.next_heartbeat_us += self.cfg.heartbeat_period_us;
                let hb = Message::Heartbeat(Heartbeat {
                    axis_error: self.axis_error,
                    axis_state: self.state.0 as u8,
                    procedure_result: 0,
                    trajectory_done: false,
                });
                if self.emit(&hb, out) {
                    self.stats.heartbeats += 1;
                }
            }
            if self.cfg.encoder_period_us > 0 && self.now_us >= self.next_encoder_us {
                self.next_encoder_us += self.cfg.encoder_period_us;
                self.emit(
                    &Message::EncoderEstimates {
                        pos: self.pos,
                        vel: self.vel,
                    },
                    out,
                );
            }
        }
    }

    fn integrate(&mut self, step_us: u64) {
        let dt = step_us as f32 * 1e-6;
        let target = if self.state == AxisState::CLOSED_LOOP_CONTROL
            && self.control_mode == ControlMode::VELOCITY
        {
            self.setpoint.clamp(-self.vel_limit, self.vel_limit)
        } else {
            0.0
        };
        let mut dv = (target - self.vel) * (dt / self.cfg.time_constant_s).min(1.0);
        let max_dv = self.cfg.accel_limit * dt;
        dv = dv.clamp(-max_dv, max_dv);
        self.vel += dv;
        self.pos += self.vel * dt;
    }

    fn emit(&mut self, msg: &Message, out: &mut dyn FnMut(CanFrame)) -> bool {
        if self.faults.silent {
            return false;
        }
        self.tx_count = self.tx_count.wrapping_add(1);
        if self.faults.drop_tx_every > 0 && self.tx_count % self.faults.drop_tx_every == 0 {
            self.stats.dropped += 1;
            return false;
        }
        let Ok(mut f) = cansimple::encode::<CanFrame>(self.cfg.node, msg) else {
            return false;
        };
        if self.faults.corrupt_tx_every > 0 && self.tx_count % self.faults.corrupt_tx_every == 0 {
            f = corrupt(&f);
        }
        self.stats.tx += 1;
        out(f);
        true
    }

    /// Handles one received frame at `now_us` (advance to `now_us` first). Frames for
    /// other nodes or other id ranges are ignored; replies go to `out`.
    pub fn handle(&mut self, frame: &CanFrame, out: &mut dyn FnMut(CanFrame)) {
        let Ok((node, _cmd)) = cansimple::split_id(frame) else {
            return;
        };
        if node != self.cfg.node {
            return;
        }
        self.rx_count = self.rx_count.wrapping_add(1);
        if self.faults.drop_rx_every > 0 && self.rx_count % self.faults.drop_rx_every == 0 {
            self.stats.dropped += 1;
            return;
        }
        let msg = match cansimple::decode(frame) {
            Ok((_, m)) => m,
            Err(_) => {
                self.stats.rejected += 1;
                return;
            }
        };
        self.stats.rx += 1;
        self.last_feed_us = self.now_us;
        match msg {
            Message::Estop => self.disarm(AXIS_ERROR_ESTOP_REQUESTED),
            Message::SetAxisState(s) => {
                if s == AxisState::CLOSED_LOOP_CONTROL {
                    if self.axis_error == 0 {
                        self.state = s;
                    }
                } else if s == AxisState::IDLE {
                    self.state = s;
                } else {
                    self.stats.rejected += 1;
                }
            }
            Message::SetControllerMode {
                control_mode,
                input_mode,
            } => {
                self.control_mode = control_mode;
                self.input_mode = input_mode;
            }
            Message::SetInputVel { vel, torque_ff } => {
                if vel.is_finite() && torque_ff.is_finite() {
                    self.setpoint = vel;
                } else {
                    self.stats.rejected += 1;
                }
            }
            Message::SetLimits {
                vel_limit,
                current_limit,
            } => {
                if vel_limit.is_finite() && vel_limit > 0.0 && current_limit.is_finite() {
                    self.vel_limit = vel_limit;
                } else {
                    self.stats.rejected += 1;
                }
            }
            Message::ClearErrors { .. } => {
                self.axis_error = 0;
            }
            Message::GetErrorRequest => {
                let m = Message::Error {
                    active_errors: self.axis_error,
                    disarm_reason: self.disarm_reason,
                };
                self.emit(&m, out);
            }
            Message::GetEncoderEstimatesRequest => {
                self.emit(
                    &Message::EncoderEstimates {
                        pos: self.pos,
                        vel: self.vel,
                    },
                    out,
                );
            }
            // messages an axis sends, not receives
            Message::Heartbeat(_) | Message::Error { .. } | Message::EncoderEstimates { .. } => {}
        }
    }
}

fn corrupt(f: &CanFrame) -> CanFrame {
    use embedded_can::Frame;
    let mut d = [0u8; 8];
    let n = f.dlc();
    d[..n].copy_from_slice(f.data());
    if n > 0 {
        d[0] ^= 1;
    }
    CanFrame::new(f.id(), &d[..n]).unwrap_or(*f)
}

/// The three wheel axes of the robot on one bus endpoint, stepped together.
#[derive(Debug)]
pub struct OdriveRig<B: crate::can::bus::CanBus> {
    /// The axes, wheel order.
    pub axes: Vec<VirtualOdrive>,
    bus: B,
}

impl<B: crate::can::bus::CanBus> OdriveRig<B> {
    /// Axes for `nodes`, all with `base` settings (node replaced).
    pub fn new(bus: B, nodes: &[NodeId], base: OdriveConfig, now_us: u64) -> SimResult<Self> {
        let axes = nodes
            .iter()
            .map(|&n| VirtualOdrive::new(OdriveConfig { node: n, ..base }, now_us))
            .collect::<SimResult<Vec<_>>>()?;
        Ok(OdriveRig { axes, bus })
    }

    /// Delivers all pending frames, then advances every axis to `now_us`. Bus errors
    /// are returned (the axes keep their state).
    pub fn poll(&mut self, now_us: u64) -> Result<(), crate::can::bus::BusError> {
        let mut outgoing = Vec::new();
        while let Some(f) = self.bus.recv()? {
            for a in &mut self.axes {
                a.handle(&f, &mut |o| outgoing.push(o));
            }
        }
        for a in &mut self.axes {
            a.advance(now_us, &mut |o| outgoing.push(o));
        }
        for f in &outgoing {
            self.bus.send(f)?;
        }
        Ok(())
    }

    /// Motor velocities (rev/s), wheel order.
    pub fn velocities(&self) -> Vec<f32> {
        self.axes.iter().map(|a| a.velocity()).collect()
    }
}
