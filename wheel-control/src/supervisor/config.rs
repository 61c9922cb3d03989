//! Supervisor configuration and its validation.

use core::fmt;

use crate::cansimple::{InputMode, MAX_NODE_ID};
use crate::odrive_endpoints::{EndpointTable, MAX_CONFIG_TABLES};
use crate::time::Duration;

/// A node is declared lost when its heartbeat is missing for more than this many
/// heartbeat periods (DESIGN.md safety list).
pub const HEARTBEAT_LOSS_PERIODS: u64 = 3;

/// What the supervisor needs to know about the bus and its timeouts. All times in µs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorConfig {
    /// CANSimple node id of each wheel (index = wheel index), distinct, 0..=7.
    pub nodes: [u8; 3],
    /// The ODrives' heartbeat period (`heartbeat_msg_rate_ms`), µs.
    pub heartbeat_period_us: u64,
    /// Longest time Arming may take before it latches a fault, µs.
    pub arming_timeout_us: u64,
    /// A setpoint older than this is replaced by zero velocity, µs.
    pub deadman_timeout_us: u64,
    /// Input mode requested while arming (passthrough or velocity ramp).
    pub input_mode: InputMode,
    /// Largest |setpoint| accepted, rev/s; larger ones are rejected (a sanity
    /// bound behind the motion layer's own limits).
    pub max_wheel_rev_s: f32,
    /// The ODrive axis watchdog timeout written to every node at arming, µs: if the
    /// firmware stops sending setpoints (hung, stalled, crashed), each ODrive disarms on
    /// its own after this long.
    pub odrive_watchdog_us: u64,
    /// Refuse to arm unless every node's watchdog was configured and read back. `false`
    /// arms without touching the ODrives' watchdog settings (then whatever the ODrive
    /// has — off by default — applies); `Fw_Status` shows it and the firmware warns at
    /// every arm.
    pub require_odrive_watchdog: bool,
    /// Endpoint tables for ODrives the built-in tables do not know (consulted first).
    pub odrive_endpoints: [Option<EndpointTable>; MAX_CONFIG_TABLES],
    /// Longest interval between repeated stop requests to a node that has not reported
    /// IDLE, µs. Repeats start at two heartbeat periods and double up to this, so a node
    /// that is slow to change state is not buried under requests.
    pub stop_retry_max_us: u64,
}

impl Default for SupervisorConfig {
    /// Nodes 0, 1, 2; ODrive's default 100 ms heartbeat; 2 s arming; a 150 ms
    /// deadman (three control periods of the 20 Hz policy); a 200 ms ODrive watchdog,
    /// required; stop repeats at most 1 s apart.
    fn default() -> Self {
        Self {
            nodes: [0, 1, 2],
            heartbeat_period_us: 100_000,
            arming_timeout_us: 2_000_000,
            deadman_timeout_us: 150_000,
            input_mode: InputMode::PASSTHROUGH,
            max_wheel_rev_s: 50.0,
            odrive_watchdog_us: 200_000,
            require_odrive_watchdog: true,
            odrive_endpoints: [None; MAX_CONFIG_TABLES],
            stop_retry_max_us: 1_000_000,
        }
    }
}

/// Why a [`SupervisorConfig`] is unusable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ConfigError {
    /// A node id above 7 (ids 0x100.. are the firmware's own messages).
    NodeOutOfRange {
        /// Wheel index.
        wheel: usize,
        /// The id given.
        node: u8,
    },
    /// Two wheels share a node id.
    DuplicateNode {
        /// The shared id.
        node: u8,
    },
    /// Heartbeat period is zero.
    ZeroHeartbeatPeriod,
    /// Deadman timeout is zero.
    ZeroDeadman,
    /// The arming timeout is shorter than two heartbeat periods, so a fresh
    /// closed-loop heartbeat could never arrive in time.
    ArmingTimeoutTooShort {
        /// Configured timeout.
        arming_timeout_us: u64,
        /// The minimum (2 heartbeat periods).
        min_us: u64,
    },
    /// Input mode is neither PASSTHROUGH (1) nor VEL_RAMP (2).
    UnsupportedInputMode {
        /// The mode given.
        mode: u32,
    },
    /// The setpoint bound is not a positive finite number.
    BadMaxWheelSpeed,
    /// The ODrive watchdog timeout is outside 20 ms ..= 60 s.
    BadOdriveWatchdog {
        /// The value given, µs.
        us: u64,
    },
    /// The stop repeat interval is shorter than two heartbeat periods.
    StopRetryTooShort {
        /// The value given, µs.
        us: u64,
        /// The minimum, µs.
        min_us: u64,
    },
}

/// Shortest accepted ODrive watchdog timeout (two control periods of a 100 Hz loop).
pub const MIN_ODRIVE_WATCHDOG_US: u64 = 20_000;
/// Longest accepted ODrive watchdog timeout.
pub const MAX_ODRIVE_WATCHDOG_US: u64 = 60_000_000;

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::NodeOutOfRange { wheel, node } => write!(
                f,
                "wheel {wheel}: node id {node} is above {MAX_NODE_ID}; motor nodes must be 0..=7 \
                 because ids 0x100.. carry the firmware's own messages"
            ),
            ConfigError::DuplicateNode { node } => {
                write!(
                    f,
                    "node id {node} is used by two wheels; give each ODrive axis its own id"
                )
            }
            ConfigError::ZeroHeartbeatPeriod => f.write_str(
                "heartbeat_period_us is 0; set it to the ODrive's heartbeat_msg_rate_ms × 1000",
            ),
            ConfigError::ZeroDeadman => {
                f.write_str("deadman_timeout_us is 0; use a few control periods (e.g. 150000)")
            }
            ConfigError::ArmingTimeoutTooShort {
                arming_timeout_us,
                min_us,
            } => write!(
                f,
                "arming_timeout_us {arming_timeout_us} is shorter than two heartbeat periods \
                 ({min_us} µs); no closed-loop heartbeat could arrive in time"
            ),
            ConfigError::UnsupportedInputMode { mode } => write!(
                f,
                "input mode {mode} is not supported for velocity control; use 1 (PASSTHROUGH) or \
                 2 (VEL_RAMP)"
            ),
            ConfigError::BadMaxWheelSpeed => {
                f.write_str("max_wheel_rev_s must be a positive finite number of rev/s")
            }
            ConfigError::BadOdriveWatchdog { us } => write!(
                f,
                "odrive_watchdog_us {us} is outside {MIN_ODRIVE_WATCHDOG_US}..={MAX_ODRIVE_WATCHDOG_US}; \
                 use a few control periods more than the longest expected stall (e.g. 200000)"
            ),
            ConfigError::StopRetryTooShort { us, min_us } => write!(
                f,
                "stop_retry_max_us {us} is shorter than two heartbeat periods ({min_us} µs); a \
                 node could not report IDLE before the next repeat"
            ),
        }
    }
}

impl core::error::Error for ConfigError {}

impl SupervisorConfig {
    /// Checks every field; the supervisor can only be built from a valid config.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (wheel, &node) in self.nodes.iter().enumerate() {
            if node > MAX_NODE_ID {
                return Err(ConfigError::NodeOutOfRange { wheel, node });
            }
            if self.nodes[..wheel].contains(&node) {
                return Err(ConfigError::DuplicateNode { node });
            }
        }
        if self.heartbeat_period_us == 0 {
            return Err(ConfigError::ZeroHeartbeatPeriod);
        }
        if self.deadman_timeout_us == 0 {
            return Err(ConfigError::ZeroDeadman);
        }
        let min_us = self.heartbeat_period_us.saturating_mul(2);
        if self.arming_timeout_us < min_us {
            return Err(ConfigError::ArmingTimeoutTooShort {
                arming_timeout_us: self.arming_timeout_us,
                min_us,
            });
        }
        if self.input_mode != InputMode::PASSTHROUGH && self.input_mode != InputMode::VEL_RAMP {
            return Err(ConfigError::UnsupportedInputMode {
                mode: self.input_mode.0,
            });
        }
        if !(self.max_wheel_rev_s.is_finite() && self.max_wheel_rev_s > 0.0) {
            return Err(ConfigError::BadMaxWheelSpeed);
        }
        if !(MIN_ODRIVE_WATCHDOG_US..=MAX_ODRIVE_WATCHDOG_US).contains(&self.odrive_watchdog_us) {
            return Err(ConfigError::BadOdriveWatchdog {
                us: self.odrive_watchdog_us,
            });
        }
        if self.stop_retry_max_us < min_us {
            return Err(ConfigError::StopRetryTooShort {
                us: self.stop_retry_max_us,
                min_us,
            });
        }
        Ok(())
    }

    /// First interval between repeated stop requests to a node (two heartbeat
    /// periods: time for the node to act and report).
    pub fn stop_retry_first(&self) -> Duration {
        self.heartbeat_period().saturating_mul(2).min(self.stop_retry_max())
    }

    /// Heartbeat silence after which a node counts as lost.
    pub fn heartbeat_loss(&self) -> Duration {
        self.heartbeat_period().saturating_mul(HEARTBEAT_LOSS_PERIODS)
    }

    /// [`SupervisorConfig::heartbeat_period_us`] as a [`Duration`].
    pub fn heartbeat_period(&self) -> Duration {
        Duration::from_micros(self.heartbeat_period_us)
    }

    /// [`SupervisorConfig::arming_timeout_us`] as a [`Duration`].
    pub fn arming_timeout(&self) -> Duration {
        Duration::from_micros(self.arming_timeout_us)
    }

    /// [`SupervisorConfig::deadman_timeout_us`] as a [`Duration`].
    pub fn deadman_timeout(&self) -> Duration {
        Duration::from_micros(self.deadman_timeout_us)
    }

    /// [`SupervisorConfig::stop_retry_max_us`] as a [`Duration`].
    pub fn stop_retry_max(&self) -> Duration {
        Duration::from_micros(self.stop_retry_max_us)
    }
}
