//! Virtual ODrive axes: the motor-controller side of the bus in HIL.
//!
//! Each [`VirtualAxis`] answers the CANSimple commands an ODrive 0.6 answers
//! (`Set_Axis_State`, `Set_Input_Vel`, `Estop`, `Clear_Errors`, `Set_Limits`), and behaves
//! like a drive rather than a switch: the measured velocity follows the setpoint with a
//! first-order lag and an acceleration limit, a watchdog drops an axis that is not fed to
//! IDLE with the watchdog error bit, and `Estop` idles it with the e-stop bit — so stop
//! latencies measured in HIL include what a real drive adds. [`VirtualNodes`] holds the
//! three axes, sends heartbeats and encoder estimates on a fixed virtual-time schedule,
//! and is where faults are injected (a silent node, an axis error).

use omnidrive_wheel_control::cansimple::{
    self, AXIS_ERROR_ESTOP_REQUESTED, AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, AxisState, Heartbeat,
    Message, NodeId,
};
use omnidrive_wheel_control::geometry::NUM_WHEELS;
use omnidrive_wheel_control::protocol::CanFrame;

/// Drive behaviour of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisParams {
    /// Velocity loop time constant, s (first-order response to a setpoint step).
    pub tau_s: f32,
    /// Acceleration limit of the measured velocity, rev/s².
    pub max_accel_rev_s2: f32,
    /// Watchdog: an axis in closed loop not fed a setpoint for this long goes IDLE with
    /// [`AXIS_ERROR_WATCHDOG_TIMER_EXPIRED`]; `None` disables it.
    pub watchdog_us: Option<u64>,
}

impl Default for AxisParams {
    /// 20 ms velocity loop, 50 rev/s², 250 ms watchdog.
    fn default() -> Self {
        Self {
            tau_s: 0.02,
            max_accel_rev_s2: 50.0,
            watchdog_us: Some(250_000),
        }
    }
}

/// One ODrive axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VirtualAxis {
    /// CANSimple node id.
    pub node: u8,
    /// Axis state.
    pub state: AxisState,
    /// Axis error bits (reported in the heartbeat).
    pub error: u32,
    /// Velocity setpoint, rev/s.
    pub setpoint: f32,
    /// Measured velocity, rev/s.
    pub vel: f32,
    /// Position, rev.
    pub pos: f32,
    /// Virtual time of the last setpoint, µs.
    pub last_fed_us: u64,
    /// Velocity limit from `Set_Limits`, rev/s (setpoints are clamped to it).
    pub vel_limit: f32,
}

impl VirtualAxis {
    fn new(node: u8) -> Self {
        Self {
            node,
            state: AxisState::IDLE,
            error: 0,
            setpoint: 0.0,
            vel: 0.0,
            pos: 0.0,
            last_fed_us: 0,
            vel_limit: f32::INFINITY,
        }
    }

    fn closed_loop(&self) -> bool {
        self.state == AxisState::CLOSED_LOOP_CONTROL
    }

    fn idle(&mut self, error_bits: u32) {
        self.state = AxisState::IDLE;
        self.setpoint = 0.0;
        self.error |= error_bits;
    }

    /// Applies one command addressed to this axis at `now_us`.
    pub fn apply(&mut self, now_us: u64, msg: &Message) {
        match *msg {
            Message::SetAxisState(s) => {
                if s == AxisState::CLOSED_LOOP_CONTROL {
                    // An ODrive refuses closed loop while an error is set.
                    if self.error == 0 {
                        self.state = s;
                        self.last_fed_us = now_us;
                    }
                } else {
                    self.idle(0);
                    self.state = s;
                }
            }
            Message::SetInputVel { vel, .. } if self.closed_loop() => {
                if vel.is_finite() {
                    self.setpoint = vel.clamp(-self.vel_limit, self.vel_limit);
                    self.last_fed_us = now_us;
                }
            }
            Message::SetLimits { vel_limit, .. } if vel_limit.is_finite() && vel_limit > 0.0 => {
                self.vel_limit = vel_limit
            }
            Message::ClearErrors { .. } => self.error = 0,
            Message::Estop => self.idle(AXIS_ERROR_ESTOP_REQUESTED),
            _ => {}
        }
    }

    /// Advances the drive by `dt` seconds ending at `now_us`.
    pub fn advance(&mut self, now_us: u64, dt: f32, p: &AxisParams) {
        if self.closed_loop()
            && let Some(w) = p.watchdog_us
            && now_us.saturating_sub(self.last_fed_us) > w
        {
            self.idle(AXIS_ERROR_WATCHDOG_TIMER_EXPIRED);
        }
        // IDLE: the motor is unpowered; model it as braking at the acceleration limit.
        let target = if self.closed_loop() { self.setpoint } else { 0.0 };
        let alpha = if p.tau_s > 0.0 {
            1.0 - (-dt / p.tau_s).exp()
        } else {
            1.0
        };
        let dv = ((target - self.vel) * alpha).clamp(-p.max_accel_rev_s2 * dt, p.max_accel_rev_s2 * dt);
        let v0 = self.vel;
        self.vel += dv;
        if (target - self.vel).abs() < 1e-6 {
            self.vel = target;
        }
        self.pos += 0.5 * (v0 + self.vel) * dt;
    }
}

/// The three axes plus their reporting schedule and injected faults.
#[derive(Debug, Clone)]
pub struct VirtualNodes {
    /// Axes, wheel order.
    pub axes: [VirtualAxis; NUM_WHEELS],
    /// Drive behaviour.
    pub params: AxisParams,
    /// Heartbeat period, µs.
    pub heartbeat_period_us: u64,
    /// Encoder estimate period, µs.
    pub encoder_period_us: u64,
    /// A silent axis sends nothing (heartbeat-loss scenario); it still obeys commands.
    pub silent: [bool; NUM_WHEELS],
    next_hb: u64,
    next_enc: u64,
    last_us: Option<u64>,
    last_heartbeat_us: [Option<u64>; NUM_WHEELS],
    /// Frames addressed to one of our nodes that did not decode (counted, ignored).
    pub undecodable: u64,
}

impl VirtualNodes {
    /// Idle axes on `nodes`.
    pub fn new(nodes: [u8; NUM_WHEELS], params: AxisParams, heartbeat_period_us: u64, encoder_period_us: u64) -> Self {
        Self {
            axes: nodes.map(VirtualAxis::new),
            params,
            heartbeat_period_us: heartbeat_period_us.max(1),
            encoder_period_us: encoder_period_us.max(1),
            silent: [false; NUM_WHEELS],
            next_hb: 0,
            next_enc: 0,
            last_us: None,
            last_heartbeat_us: [None; NUM_WHEELS],
            undecodable: 0,
        }
    }

    /// Applies one frame seen on the bus at `now_us`. Returns the decoded message when it
    /// was addressed to one of the axes.
    pub fn receive(&mut self, now_us: u64, frame: &CanFrame) -> Option<(usize, Message)> {
        let node = (frame.raw_id() >> 5) as u8;
        let wheel = self.axes.iter().position(|a| a.node == node && frame.raw_id() <= 0x7FF)?;
        match cansimple::decode(frame) {
            Ok((_, msg)) => {
                self.axes[wheel].apply(now_us, &msg);
                Some((wheel, msg))
            }
            Err(_) => {
                self.undecodable += 1;
                None
            }
        }
    }

    /// Sets error bits on an axis (as a drive fault would): it goes IDLE and reports them.
    pub fn inject_error(&mut self, wheel: usize, bits: u32) {
        if let Some(a) = self.axes.get_mut(wheel) {
            a.idle(bits);
        }
    }

    /// Virtual time of the last heartbeat `wheel` sent.
    pub fn last_heartbeat_us(&self, wheel: usize) -> Option<u64> {
        self.last_heartbeat_us.get(wheel).copied().flatten()
    }

    /// Advances every axis to `now_us` and calls `emit` for each frame the axes send.
    pub fn advance(&mut self, now_us: u64, mut emit: impl FnMut(CanFrame)) {
        let dt = self.last_us.map_or(0.0, |t| now_us.saturating_sub(t) as f32 * 1e-6);
        self.last_us = Some(now_us);
        for a in self.axes.iter_mut() {
            a.advance(now_us, dt, &self.params);
        }
        if now_us >= self.next_enc {
            self.next_enc = now_us + self.encoder_period_us;
            for (a, _) in self.axes.iter().zip(self.silent).filter(|(_, s)| !s) {
                if let (Some(node), true) = (NodeId::new(a.node), a.pos.is_finite()) {
                    let msg = Message::EncoderEstimates { pos: a.pos, vel: a.vel };
                    if let Ok(f) = cansimple::encode::<CanFrame>(node, &msg) {
                        emit(f);
                    }
                }
            }
        }
        if now_us >= self.next_hb {
            self.next_hb = now_us + self.heartbeat_period_us;
            for (i, a) in self.axes.iter().enumerate() {
                if self.silent[i] {
                    continue;
                }
                let Some(node) = NodeId::new(a.node) else { continue };
                let hb = Heartbeat {
                    axis_error: a.error,
                    axis_state: a.state.0 as u8,
                    procedure_result: 0,
                    trajectory_done: false,
                };
                if let Ok(f) = cansimple::encode::<CanFrame>(node, &Message::Heartbeat(hb)) {
                    emit(f);
                    self.last_heartbeat_us[i] = Some(now_us);
                }
            }
        }
    }

    /// Measured motor velocities, rev/s.
    pub fn velocities(&self) -> [f32; NUM_WHEELS] {
        self.axes.map(|a| a.vel)
    }

    /// Whether every axis is commanded to stand still: zero setpoint or not in closed loop.
    pub fn commanded_stop(&self) -> bool {
        self.axes.iter().all(|a| !a.closed_loop() || a.setpoint == 0.0)
    }

    /// Whether every axis is in closed loop.
    pub fn all_closed_loop(&self) -> bool {
        self.axes.iter().all(|a| a.closed_loop())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(node: u8, msg: Message) -> CanFrame {
        cansimple::encode::<CanFrame>(NodeId::new(node).unwrap(), &msg).unwrap()
    }

    #[test]
    fn velocity_follows_setpoint_with_lag_and_watchdog_idles() {
        let mut n = VirtualNodes::new([0, 1, 2], AxisParams::default(), 100_000, 10_000);
        n.receive(0, &frame(1, Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL)));
        n.receive(0, &frame(1, Message::SetInputVel { vel: 2.0, torque_ff: 0.0 }));
        let mut t = 0;
        for _ in 0..2 {
            t += 10_000;
            n.advance(t, |_| {});
        }
        // The first advance only sets the clock; one 10 ms step later the velocity is
        // held by the acceleration limit: 50 rev/s² × 10 ms = 0.5 rev/s, not the setpoint.
        let v = n.axes[1].vel;
        assert!((v - 0.5).abs() < 1e-6, "accel-limited {v}");
        for _ in 0..20 {
            t += 10_000;
            n.advance(t, |_| {});
        }
        assert!((n.axes[1].vel - 2.0).abs() < 0.01, "settled {}", n.axes[1].vel);
        // Not fed for > 250 ms -> IDLE with the watchdog bit, velocity decays to 0.
        for _ in 0..45 {
            t += 10_000;
            n.advance(t, |_| {});
        }
        assert_eq!(n.axes[1].state, AxisState::IDLE);
        assert_eq!(n.axes[1].error & AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, AXIS_ERROR_WATCHDOG_TIMER_EXPIRED);
        assert_eq!(n.axes[1].vel, 0.0);
        // Closed loop refused until errors are cleared.
        n.receive(t, &frame(1, Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL)));
        assert_eq!(n.axes[1].state, AxisState::IDLE);
        n.receive(t, &frame(1, Message::ClearErrors { identify: false }));
        n.receive(t, &frame(1, Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL)));
        assert_eq!(n.axes[1].state, AxisState::CLOSED_LOOP_CONTROL);
    }

    #[test]
    fn heartbeats_follow_schedule_and_silence() {
        let mut n = VirtualNodes::new([0, 1, 2], AxisParams::default(), 100_000, 10_000);
        n.silent[2] = true;
        let mut hb = [0; 3];
        for k in 0..=50u64 {
            n.advance(k * 10_000, |f| {
                if let Ok((node, Message::Heartbeat(_))) = cansimple::decode(&f) {
                    hb[node.get() as usize] += 1;
                }
            });
        }
        assert_eq!(hb, [6, 6, 0]);
        assert_eq!(n.last_heartbeat_us(0), Some(500_000));
        assert_eq!(n.last_heartbeat_us(2), None);
    }
}
