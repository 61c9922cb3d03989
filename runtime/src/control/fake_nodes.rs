//! Test double: three ODrive axes that answer the CANSimple commands the loop sends
//! (closed loop on `Set_Axis_State(8)`, velocity on `Set_Input_Vel`, idle + error bit on
//! `Estop`), integrate their velocity into positions and send heartbeats and encoder
//! estimates at fixed virtual-time periods. Shared by the runtime's control tests and
//! the firmware's integration tests (`#[path]`-included there), so both drive the
//! same plant. Not the simulator: no world, no dynamics beyond `pos += vel·dt`.

use omnidrive_wheel_control::cansimple::{self, AxisState, Heartbeat, Message, NodeId};
use omnidrive_wheel_control::protocol::CanFrame;

/// One axis.
#[derive(Debug, Clone, Copy)]
pub struct FakeAxis {
    /// CANSimple node id.
    pub node: u8,
    /// Axis state.
    pub state: AxisState,
    /// Axis error bits.
    pub error: u32,
    /// Velocity setpoint, rev/s.
    pub vel: f32,
    /// Position, rev.
    pub pos: f32,
    /// When false the axis sends nothing (heartbeat loss scenario).
    pub alive: bool,
}

/// Three axes plus their reporting schedule.
#[derive(Debug, Clone)]
pub struct FakeNodes {
    /// The axes, wheel order.
    pub axes: [FakeAxis; 3],
    /// Heartbeat period, µs.
    pub heartbeat_period_us: u64,
    /// Encoder estimate period, µs.
    pub encoder_period_us: u64,
    next_hb: u64,
    next_enc: u64,
    last_us: Option<u64>,
}

impl FakeNodes {
    /// Idle axes on `nodes`.
    pub fn new(nodes: [u8; 3], heartbeat_period_us: u64, encoder_period_us: u64) -> Self {
        let axis = |node| FakeAxis {
            node,
            state: AxisState::IDLE,
            error: 0,
            vel: 0.0,
            pos: 0.0,
            alive: true,
        };
        Self {
            axes: [axis(nodes[0]), axis(nodes[1]), axis(nodes[2])],
            heartbeat_period_us,
            encoder_period_us,
            next_hb: 0,
            next_enc: 0,
            last_us: None,
        }
    }

    /// Applies one frame the firmware sent.
    pub fn receive(&mut self, frame: &CanFrame) {
        let Ok((node, msg)) = cansimple::decode(frame) else {
            return;
        };
        for a in self.axes.iter_mut().filter(|a| a.node == node.get()) {
            match msg {
                Message::SetAxisState(s) => {
                    a.state = s;
                    if s != AxisState::CLOSED_LOOP_CONTROL {
                        a.vel = 0.0;
                    }
                }
                Message::SetInputVel { vel, .. } if a.state == AxisState::CLOSED_LOOP_CONTROL => {
                    a.vel = vel
                }
                Message::ClearErrors { .. } => a.error = 0,
                Message::Estop => {
                    a.state = AxisState::IDLE;
                    a.vel = 0.0;
                    a.error |= cansimple::AXIS_ERROR_ESTOP_REQUESTED;
                }
                _ => {}
            }
        }
    }

    /// Advances to `now_us` and calls `emit` for every frame the axes send.
    pub fn advance(&mut self, now_us: u64, mut emit: impl FnMut(CanFrame)) {
        let dt = self
            .last_us
            .map_or(0.0, |t| now_us.saturating_sub(t) as f32 * 1e-6);
        self.last_us = Some(now_us);
        for a in self.axes.iter_mut() {
            a.pos += a.vel * dt;
        }
        if now_us >= self.next_enc {
            self.next_enc = now_us + self.encoder_period_us;
            for a in self.axes.iter().filter(|a| a.alive) {
                let node = NodeId::new(a.node).expect("test node id");
                let f = cansimple::encode::<CanFrame>(
                    node,
                    &Message::EncoderEstimates {
                        pos: a.pos,
                        vel: a.vel,
                    },
                );
                emit(f.expect("encoder frame"));
            }
        }
        if now_us >= self.next_hb {
            self.next_hb = now_us + self.heartbeat_period_us;
            for a in self.axes.iter().filter(|a| a.alive) {
                let node = NodeId::new(a.node).expect("test node id");
                let hb = Heartbeat {
                    axis_error: a.error,
                    axis_state: a.state.0 as u8,
                    procedure_result: 0,
                    trajectory_done: false,
                };
                emit(
                    cansimple::encode::<CanFrame>(node, &Message::Heartbeat(hb))
                        .expect("heartbeat frame"),
                );
            }
        }
    }

    /// Motor velocities of the three axes, rev/s.
    pub fn velocities(&self) -> [f32; 3] {
        [self.axes[0].vel, self.axes[1].vel, self.axes[2].vel]
    }
}

/// The `Set_Input_Vel` setpoints in `frames`, as (node, rev/s).
pub fn set_input_vels<'a>(
    frames: impl IntoIterator<Item = &'a CanFrame>,
) -> impl Iterator<Item = (u8, f32)> {
    frames
        .into_iter()
        .filter_map(|f| match cansimple::decode(f) {
            Ok((node, Message::SetInputVel { vel, .. })) => Some((node.get(), vel)),
            _ => None,
        })
}
