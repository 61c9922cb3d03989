//! The firmware's TOML configuration, read and validated once at start-up.
//!
//! Every table maps onto a type of the crate that uses it (`[robot]` is
//! [`RobotGeometry`], `[motion]` is [`MotionConfig`], `[supervisor]` the supervisor's
//! timeouts), so there is one definition of each setting. [`Config::load`] reports the
//! first problem with the file name, the field and what to do; nothing is checked
//! again on the hot path. See `config/firmware.hil.toml` for every key.

use std::path::{Path, PathBuf};

use omnidrive_runtime::control::{self, ControlConfig};
use omnidrive_wheel_control::cansimple::InputMode;
use omnidrive_wheel_control::geometry::RobotGeometry;
use omnidrive_wheel_control::motion::MotionConfig;
use omnidrive_wheel_control::odrive_endpoints::{
    EndpointIds, EndpointTable, MAX_CONFIG_TABLES, TableSource, Triple,
};
use omnidrive_wheel_control::protocol::firmware::{Mode, ModelInfo};
use omnidrive_wheel_control::supervisor::SupervisorConfig;
use serde::Deserialize;
use thiserror::Error;

use crate::frame_header::MAX_SIDE;
use crate::frame_source::replay::ReplayTiming;
use crate::frame_source::v4l2::{self, PixelFormatChoice};

/// `[can]`: the bus.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanConfig {
    /// SocketCAN interface (`vcan0`, `can0`), or `fake` for the in-process bus.
    pub interface: String,
    /// Let the kernel drop ids outside `0x000..=0x11F` (see the transport docs).
    #[serde(default = "yes")]
    pub kernel_filter: bool,
}

fn yes() -> bool {
    true
}

/// How the loop is clocked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// Tick every `control_period_ms` on the monotonic clock.
    Monotonic,
    /// Tick once per `Fw_Time_Sync` frame at the virtual time it carries.
    Lockstep,
}

/// `[clock]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClockConfig {
    /// Monotonic or lockstep.
    pub mode: ClockMode,
    /// Control tick period in monotonic mode, ms (1..=100).
    #[serde(default = "default_period")]
    pub control_period_ms: u32,
    /// Lockstep is for a simulator's bus: refused on any interface but `vcan*` and
    /// `fake` unless this is set (a robot whose sync source stops never ticks again).
    #[serde(default)]
    pub allow_lockstep_on_real_bus: bool,
    /// Lockstep: no `Fw_Time_Sync` for this long (wall clock, ms) latches
    /// Fault(SyncLost) and stops the wheels (0 = never; only for debugging).
    #[serde(default = "default_sync_timeout")]
    pub sync_timeout_ms: u32,
    /// Lockstep: a sync more than this far ahead of the last one (ms of virtual time)
    /// latches Fault(SyncJump).
    #[serde(default = "default_max_sync_step")]
    pub max_sync_step_ms: u32,
    /// Lockstep: this many syncs in a row with the same time latch Fault(SyncStalled)
    /// (time that does not advance would keep a decision fresh for ever).
    #[serde(default = "default_max_stalled_syncs")]
    pub max_stalled_syncs: u32,
    /// Monotonic: decide on a camera frame the moment it arrives and send its
    /// `Set_Input_Vel` in the same wake-up (default), or wait for the next tick
    /// (`false`, the old behaviour: up to one control period later). Lockstep always
    /// decides on the tick.
    #[serde(default = "default_true")]
    pub decide_on_arrival: bool,
}

fn default_true() -> bool {
    true
}

fn default_period() -> u32 {
    10
}
fn default_sync_timeout() -> u32 {
    500
}
fn default_max_sync_step() -> u32 {
    1_000
}
fn default_max_stalled_syncs() -> u32 {
    3
}

/// Whether `iface` is a bus with no robot on it (virtual CAN or the in-process bus).
pub fn is_simulated_bus(iface: &str) -> bool {
    iface == crate::app::FAKE_INTERFACE || iface.starts_with("vcan")
}

/// How the policy drives the robot in auto mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyMotion {
    /// One action = one 0.1 m step closed on odometry (as in training).
    Step,
    /// One action = drive in its direction at `velocity_mps` until the next decision.
    Velocity,
}

/// Mode at start-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartMode {
    /// The policy drives.
    Auto,
    /// Host teleop commands drive.
    Teleop,
}

/// `[policy]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// Model blob; the previous good blob is kept at `<model>.prev` (A/B slots).
    pub model: PathBuf,
    /// Step or velocity mode for policy actions.
    #[serde(default = "default_policy_motion")]
    pub motion: PolicyMotion,
    /// Speed of a velocity-mode action, m/s.
    #[serde(default = "default_velocity")]
    pub velocity_mps: f32,
    /// Mode at start-up.
    #[serde(default = "default_start_mode")]
    pub start_mode: StartMode,
}

fn default_policy_motion() -> PolicyMotion {
    PolicyMotion::Step
}
fn default_velocity() -> f32 {
    0.2
}
fn default_start_mode() -> StartMode {
    StartMode::Auto
}

/// Which frame source to use.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameSourceKind {
    /// Unix socket fed by the simulator (`socket_path`).
    Socket,
    /// Recorded directory (`replay_dir`).
    Replay,
    /// V4L2 camera (`device`, `pixel_format`); needs a firmware built with the crate
    /// feature `v4l2`.
    V4l2,
    /// In-process slot (the demo / tests construct the firmware with it).
    InProcess,
    /// No camera (teleop only).
    None,
}

/// `[frames]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FramesConfig {
    /// The source.
    pub source: FrameSourceKind,
    /// Camera width, pixels (checked against the model's input at start-up).
    pub width: u16,
    /// Camera height, pixels.
    pub height: u16,
    /// Socket path for `source = "socket"`.
    #[serde(default)]
    pub socket_path: Option<PathBuf>,
    /// Recording directory for `source = "replay"`.
    #[serde(default)]
    pub replay_dir: Option<PathBuf>,
    /// Release recorded frames at their absolute time or relative to the first poll.
    #[serde(default = "default_replay_timing")]
    pub replay_timing: ReplayTiming,
    /// V4L2 device for `source = "v4l2"` (default `/dev/video0`).
    #[serde(default)]
    pub device: Option<PathBuf>,
    /// Camera pixel format for `source = "v4l2"`: `auto` (YUYV, else MJPEG, else RGB24),
    /// or force `yuyv`, `mjpeg`, `rgb24`.
    #[serde(default)]
    pub pixel_format: PixelFormatChoice,
}

impl FramesConfig {
    /// The V4L2 device node (`frames.device`, default `/dev/video0`).
    pub fn v4l2_device(&self) -> PathBuf {
        self.device
            .clone()
            .unwrap_or_else(|| PathBuf::from(v4l2::DEFAULT_DEVICE))
    }
}

fn default_replay_timing() -> ReplayTiming {
    ReplayTiming::Absolute
}

/// `[status]`: firmware reports on the bus.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StatusConfig {
    /// Period of `Fw_Status` / `Fw_Counters` / `Fw_Odometry`, ms.
    #[serde(default = "default_status_period")]
    pub period_ms: u32,
}

fn default_status_period() -> u32 {
    100
}

impl Default for StatusConfig {
    fn default() -> Self {
        Self {
            period_ms: default_status_period(),
        }
    }
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// `[can]`.
    pub can: CanConfig,
    /// `[clock]`.
    pub clock: ClockConfig,
    /// `[robot]`: wheel geometry and node ids.
    pub robot: RobotGeometry,
    /// `[motion]`: speeds, accelerations, step mode.
    #[serde(default)]
    pub motion: MotionConfig,
    /// `[supervisor]`: heartbeat, arming and deadman timeouts.
    #[serde(default)]
    pub supervisor: SupervisorSection,
    /// `[policy]`.
    pub policy: PolicyConfig,
    /// `[frames]`.
    pub frames: FramesConfig,
    /// `[status]`.
    #[serde(default)]
    pub status: StatusConfig,
    /// `[realtime]`: memory locking, `SCHED_FIFO`, CPU affinity (all off by default).
    #[serde(default)]
    pub realtime: crate::realtime::RealtimeConfig,
}

/// One `[[supervisor.odrive_endpoints]]` entry: the ids of an ODrive firmware/board
/// from its release's `flat_endpoints.json`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndpointTableSection {
    /// `fw_version` of the file, `major.minor.revision` (a `-N` suffix is ignored).
    pub fw_version: String,
    /// `hw_version` of the file, `major.minor.variant`.
    pub hw_version: String,
    /// Id of `axis0.config.watchdog_timeout`.
    pub watchdog_timeout: u16,
    /// Id of `axis0.config.enable_watchdog`.
    pub enable_watchdog: u16,
    /// Id of `axis0.watchdog_feed`.
    pub watchdog_feed: u16,
}

fn parse_triple(s: &str) -> Option<Triple> {
    let core = s.split('-').next()?;
    let mut it = core.split('.').map(|p| p.trim().parse::<u8>());
    let t = Triple(it.next()?.ok()?, it.next()?.ok()?, it.next()?.ok()?);
    it.next().is_none().then_some(t)
}

impl EndpointTableSection {
    /// The table, or what is wrong with the version strings.
    pub fn table(&self) -> Result<EndpointTable, String> {
        let fw = parse_triple(&self.fw_version)
            .ok_or_else(|| format!("fw_version {:?} is not major.minor.revision", self.fw_version))?;
        let hw = parse_triple(&self.hw_version)
            .ok_or_else(|| format!("hw_version {:?} is not major.minor.variant", self.hw_version))?;
        Ok(EndpointTable {
            firmware: fw,
            hardware: hw,
            ids: EndpointIds {
                watchdog_timeout: self.watchdog_timeout,
                enable_watchdog: self.enable_watchdog,
                watchdog_feed: self.watchdog_feed,
            },
            source: TableSource::Config,
        })
    }
}

/// `[supervisor]`: the safety timeouts, in ms.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorSection {
    /// Period at which the ODrives send heartbeats; a node silent for more than three
    /// periods is a fault.
    pub heartbeat_period_ms: u32,
    /// Longest the arming sequence may take before it is a fault.
    pub arming_timeout_ms: u32,
    /// Longest the loop may go without a fresh motion decision (policy output, teleop
    /// command) before the wheels are zeroed; also the supervisor's setpoint deadman.
    pub deadman_ms: u32,
    /// ODrive input mode requested while arming: `passthrough` or `vel_ramp`.
    pub input_mode: InputModeName,
    /// The ODrive axis watchdog timeout written to every node at arming, ms.
    pub odrive_watchdog_ms: u32,
    /// Refuse to arm unless every node's watchdog was configured and read back.
    pub require_odrive_watchdog: bool,
    /// Endpoint ids for ODrives the built-in tables do not know (at most 4).
    pub odrive_endpoints: Vec<EndpointTableSection>,
    /// Longest interval between repeated stop requests to a node not yet IDLE, ms.
    pub stop_retry_max_ms: u32,
}

/// `supervisor.input_mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputModeName {
    /// Setpoints applied as sent (the firmware does the ramping).
    Passthrough,
    /// The ODrive ramps to each setpoint at its own configured rate.
    VelRamp,
}

impl Default for SupervisorSection {
    fn default() -> Self {
        Self {
            heartbeat_period_ms: 100,
            arming_timeout_ms: 2_000,
            deadman_ms: 150,
            input_mode: InputModeName::Passthrough,
            odrive_watchdog_ms: 200,
            require_odrive_watchdog: true,
            odrive_endpoints: Vec::new(),
            stop_retry_max_ms: 1_000,
        }
    }
}

/// Why a configuration was refused.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// Not valid TOML, or a key is missing, unknown or of the wrong type.
    #[error("config {path}: {message}")]
    Parse {
        /// File.
        path: PathBuf,
        /// The parser's message (names the line and key).
        message: String,
    },
    /// A value is out of range.
    #[error("config {path}: {field}: {reason}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// Dotted key, e.g. `frames.socket_path`.
        field: String,
        /// What is wrong and what to do.
        reason: String,
    },
}

/// The optional parts a firmware build has, which decide whether a config can run on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Features {
    /// The V4L2 camera source (crate feature `v4l2`).
    pub v4l2: bool,
}

impl Features {
    /// This build's.
    pub const THIS_BUILD: Features = Features { v4l2: v4l2::BUILT };

    /// Those of the firmware binary `bytes` (e.g. one cross-built for the robot, which this
    /// machine cannot run): read from the marker each feature links in.
    pub fn of_binary(bytes: &[u8]) -> Features {
        Features { v4l2: bytes.windows(v4l2::MARKER.len()).any(|w| w == v4l2::MARKER) }
    }
}

impl Config {
    /// Reads, parses and validates `path` for this build.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::load_for(path, Features::THIS_BUILD)
    }

    /// Reads, parses and validates `path` for a firmware with `features`.
    pub fn load_for(path: &Path, features: Features) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.into(),
            source,
        })?;
        Self::parse_for(&text, path, features)
    }

    /// Parses and validates TOML text for this build; `path` is used in messages and to
    /// resolve relative paths (relative to the config file's directory).
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        Self::parse_for(text, path, Features::THIS_BUILD)
    }

    /// [`Config::parse`] for a firmware with `features`.
    pub fn parse_for(text: &str, path: &Path, features: Features) -> Result<Self, ConfigError> {
        let mut cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.into(),
            message: e.to_string(),
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        let resolve = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        resolve(&mut cfg.policy.model);
        if let Some(p) = cfg.frames.socket_path.as_mut() {
            resolve(p);
        }
        if let Some(p) = cfg.frames.replay_dir.as_mut() {
            resolve(p);
        }
        cfg.validate(path, features)?;
        Ok(cfg)
    }

    fn validate(&self, path: &Path, features: Features) -> Result<(), ConfigError> {
        let bad = |field: &str, reason: String| ConfigError::Invalid {
            path: path.into(),
            field: field.into(),
            reason,
        };
        if let Err((field, reason)) = self.realtime.check() {
            return Err(bad(field, reason));
        }
        if self.can.interface.trim().is_empty() {
            return Err(bad(
                "can.interface",
                "must name a SocketCAN interface (e.g. \"vcan0\") or \"fake\"".into(),
            ));
        }
        if self.can.interface.len() > 15 {
            return Err(bad(
                "can.interface",
                format!(
                    "{:?} is longer than Linux's 15-character interface names",
                    self.can.interface
                ),
            ));
        }
        if !(1..=100).contains(&self.clock.control_period_ms) {
            return Err(bad(
                "clock.control_period_ms",
                format!("{} ms is outside 1..=100", self.clock.control_period_ms),
            ));
        }
        self.check_clock_for_bus(path)?;
        if self.clock.max_sync_step_ms < self.clock.control_period_ms {
            return Err(bad(
                "clock.max_sync_step_ms",
                format!(
                    "{} ms is shorter than one control period ({} ms)",
                    self.clock.max_sync_step_ms, self.clock.control_period_ms
                ),
            ));
        }
        if self.clock.max_stalled_syncs == 0 {
            return Err(bad(
                "clock.max_stalled_syncs",
                "must be at least 1".into(),
            ));
        }
        if self.supervisor.odrive_endpoints.len() > MAX_CONFIG_TABLES {
            return Err(bad(
                "supervisor.odrive_endpoints",
                format!(
                    "{} tables; at most {MAX_CONFIG_TABLES}",
                    self.supervisor.odrive_endpoints.len()
                ),
            ));
        }
        for (i, t) in self.supervisor.odrive_endpoints.iter().enumerate() {
            t.table()
                .map_err(|e| bad(&format!("supervisor.odrive_endpoints[{i}]"), e))?;
        }
        self.robot
            .validate()
            .map_err(|e| bad("robot", e.to_string()))?;
        self.motion
            .validate()
            .map_err(|e| bad("motion", e.to_string()))?;
        let s = &self.supervisor;
        for (field, v, lo, hi) in [
            (
                "supervisor.heartbeat_period_ms",
                s.heartbeat_period_ms,
                1,
                10_000,
            ),
            (
                "supervisor.arming_timeout_ms",
                s.arming_timeout_ms,
                10,
                60_000,
            ),
            ("supervisor.deadman_ms", s.deadman_ms, 1, 10_000),
            ("supervisor.odrive_watchdog_ms", s.odrive_watchdog_ms, 20, 60_000),
            ("supervisor.stop_retry_max_ms", s.stop_retry_max_ms, 1, 60_000),
        ] {
            if !(lo..=hi).contains(&v) {
                return Err(bad(field, format!("{v} ms is outside {lo}..={hi}")));
            }
        }
        self.supervisor_config()
            .validate()
            .map_err(|e| bad("supervisor", e.to_string()))?;
        if !(self.policy.velocity_mps.is_finite() && self.policy.velocity_mps > 0.0) {
            return Err(bad(
                "policy.velocity_mps",
                format!("{} must be a finite speed > 0", self.policy.velocity_mps),
            ));
        }
        if self.policy.velocity_mps > self.motion.max_speed_mps {
            return Err(bad(
                "policy.velocity_mps",
                format!(
                    "{} m/s exceeds motion.max_speed_mps = {}",
                    self.policy.velocity_mps, self.motion.max_speed_mps
                ),
            ));
        }
        let f = &self.frames;
        for (field, v) in [("frames.width", f.width), ("frames.height", f.height)] {
            if v == 0 || v > MAX_SIDE {
                return Err(bad(field, format!("{v} is outside 1..={MAX_SIDE} pixels")));
            }
        }
        match f.source {
            FrameSourceKind::Socket if f.socket_path.is_none() => {
                return Err(bad(
                    "frames.socket_path",
                    "required when frames.source = \"socket\"".into(),
                ));
            }
            FrameSourceKind::Replay if f.replay_dir.is_none() => {
                return Err(bad(
                    "frames.replay_dir",
                    "required when frames.source = \"replay\"".into(),
                ));
            }
            FrameSourceKind::V4l2 if !features.v4l2 => {
                return Err(bad(
                    "frames.source",
                    "\"v4l2\" is not built into this firmware: rebuild it with `cargo build -p omnidrive-firmware --features v4l2` (needs libclang-dev, see docs/camera.md), or use \"socket\", \"replay\" or \"none\"".into(),
                ));
            }
            FrameSourceKind::V4l2
                if f.pixel_format == PixelFormatChoice::Yuyv && !f.width.is_multiple_of(2) =>
            {
                return Err(bad(
                    "frames.width",
                    format!(
                        "{} is odd, but YUYV packs pixels in pairs: use an even width",
                        f.width
                    ),
                ));
            }
            _ => {}
        }
        if !(1..=60_000).contains(&self.status.period_ms) {
            return Err(bad(
                "status.period_ms",
                format!("{} ms is outside 1..=60000", self.status.period_ms),
            ));
        }
        Ok(())
    }

    /// Refuses lockstep on a bus that may have a robot on it (anything but `vcan*` and
    /// `fake`) unless `clock.allow_lockstep_on_real_bus` is set. Run again after the
    /// command line replaced the interface or the clock mode.
    pub fn check_clock_for_bus(&self, path: &Path) -> Result<(), ConfigError> {
        if self.clock.mode == ClockMode::Lockstep
            && !self.clock.allow_lockstep_on_real_bus
            && !is_simulated_bus(&self.can.interface)
        {
            return Err(ConfigError::Invalid {
                path: path.into(),
                field: "clock.mode".into(),
                reason: format!(
                    "\"lockstep\" on {:?}: lockstep ticks only when a simulator sends \
                     Fw_Time_Sync, so on a robot's bus a lost simulator would leave the \
                     ODrives on their last setpoint. Use mode = \"monotonic\" on a robot; \
                     lockstep belongs on vcan* or fake (set clock.allow_lockstep_on_real_bus \
                     = true only for a HIL rig on real CAN hardware)",
                    self.can.interface
                ),
            });
        }
        Ok(())
    }

    /// The supervisor's settings: node ids from `[robot]`, timeouts from `[supervisor]`,
    /// the setpoint sanity bound 10 % above `motion.max_motor_rev_s`.
    pub fn supervisor_config(&self) -> SupervisorConfig {
        SupervisorConfig {
            nodes: self.robot.node_ids(),
            heartbeat_period_us: self.supervisor.heartbeat_period_ms as u64 * 1000,
            arming_timeout_us: self.supervisor.arming_timeout_ms as u64 * 1000,
            deadman_timeout_us: self.supervisor.deadman_ms as u64 * 1000,
            input_mode: match self.supervisor.input_mode {
                InputModeName::Passthrough => InputMode::PASSTHROUGH,
                InputModeName::VelRamp => InputMode::VEL_RAMP,
            },
            max_wheel_rev_s: self.motion.max_motor_rev_s * 1.1,
            odrive_watchdog_us: self.supervisor.odrive_watchdog_ms as u64 * 1000,
            require_odrive_watchdog: self.supervisor.require_odrive_watchdog,
            odrive_endpoints: core::array::from_fn(|i| {
                self.supervisor
                    .odrive_endpoints
                    .get(i)
                    .and_then(|t| t.table().ok())
            }),
            stop_retry_max_us: self.supervisor.stop_retry_max_ms as u64 * 1000,
        }
    }

    /// The control loop's settings.
    pub fn control_config(&self, model_info: Option<ModelInfo>) -> ControlConfig {
        ControlConfig {
            geometry: self.robot,
            motion: self.motion,
            supervisor: self.supervisor_config(),
            policy_motion: match self.policy.motion {
                PolicyMotion::Step => control::PolicyMotion::Step,
                PolicyMotion::Velocity => control::PolicyMotion::Velocity {
                    speed_mps: self.policy.velocity_mps,
                },
            },
            start_mode: match self.policy.start_mode {
                StartMode::Auto => Mode::Auto,
                StartMode::Teleop => Mode::Teleop,
            },
            decision_timeout_us: self.supervisor.deadman_ms as u64 * 1000,
            status_period_us: self.status.period_ms as u64 * 1000,
            model_info,
            lockstep: self.clock.mode == ClockMode::Lockstep,
        }
    }

    /// Where the previous good model blob is kept: `<model>.prev`.
    pub fn model_prev_path(&self) -> PathBuf {
        let mut p = self.policy.model.clone().into_os_string();
        p.push(".prev");
        p.into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = include_str!("../../../config/firmware.hil.toml");

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(text, Path::new("/etc/omnidrive/firmware.toml"))
    }

    fn with(replace: &str, by: &str) -> String {
        assert!(EXAMPLE.contains(replace), "example lacks {replace:?}");
        EXAMPLE.replacen(replace, by, 1)
    }

    #[test]
    fn example_parses_and_resolves_relative_paths() {
        let c = parse(EXAMPLE).unwrap();
        assert_eq!(c.can.interface, "vcan0");
        assert_eq!(c.clock.mode, ClockMode::Lockstep);
        let preset = RobotGeometry::rl_srl_omnirobot();
        for (w, p) in c.robot.wheels.iter().zip(preset.wheels.iter()) {
            assert!(
                (w.angle_rad - p.angle_rad).abs() < 1e-6
                    && w.sign == p.sign
                    && w.node_id == p.node_id
            );
        }
        assert_eq!(c.robot.wheel_distance_m, preset.wheel_distance_m);
        assert_eq!(c.policy.model, PathBuf::from("/etc/omnidrive/model.odm"));
        assert_eq!(
            c.model_prev_path(),
            PathBuf::from("/etc/omnidrive/model.odm.prev")
        );
        assert_eq!((c.frames.width, c.frames.height), (224, 224));
        assert_eq!(c.frames.source, FrameSourceKind::Socket);
        assert_eq!(c.status.period_ms, 100);
        assert_eq!(c.supervisor.heartbeat_period_ms, 100);
    }

    fn invalid_field(text: &str) -> String {
        match parse(text) {
            Err(ConfigError::Invalid { field, reason, .. }) => {
                assert!(!reason.is_empty());
                field
            }
            other => panic!("expected Invalid, got {other:?}"),
        }
    }

    #[test]
    fn each_bad_value_names_its_field() {
        assert_eq!(
            invalid_field(&with("interface = \"vcan0\"", "interface = \"\"")),
            "can.interface"
        );
        assert_eq!(
            invalid_field(&with("control_period_ms = 10", "control_period_ms = 0")),
            "clock.control_period_ms"
        );
        assert_eq!(
            invalid_field(&with("wheel_radius_m = 0.03", "wheel_radius_m = -0.03")),
            "robot"
        );
        assert_eq!(invalid_field(&with("node_id = 2", "node_id = 1")), "robot");
        assert_eq!(
            invalid_field(&with("max_speed_mps = 0.25", "max_speed_mps = 0.0")),
            "motion"
        );
        assert_eq!(
            invalid_field(&with("deadman_ms = 150", "deadman_ms = 0")),
            "supervisor.deadman_ms"
        );
        assert_eq!(
            invalid_field(&with("arming_timeout_ms = 2000", "arming_timeout_ms = 150")),
            "supervisor"
        );
        assert_eq!(
            invalid_field(&with("velocity_mps = 0.2", "velocity_mps = 0.5")),
            "policy.velocity_mps"
        );
        assert_eq!(
            invalid_field(&with("width = 224", "width = 0")),
            "frames.width"
        );
        let v4l2 = with("source = \"socket\"", "source = \"v4l2\"");
        if v4l2::BUILT {
            let c = parse(&v4l2).unwrap();
            assert_eq!(c.frames.v4l2_device(), PathBuf::from("/dev/video0"));
            assert_eq!(c.frames.pixel_format, PixelFormatChoice::Auto);
            let odd = v4l2.replacen("width = 224", "width = 225", 1).replacen(
                "[frames]",
                "[frames]\npixel_format = \"yuyv\"",
                1,
            );
            assert_eq!(invalid_field(&odd), "frames.width");
        } else {
            assert_eq!(invalid_field(&v4l2), "frames.source");
            assert!(
                parse(&v4l2)
                    .unwrap_err()
                    .to_string()
                    .contains("--features v4l2")
            );
        }
        let err = parse(&with("[frames]", "[frames]\npixel_format = \"nv12\"")).unwrap_err();
        assert!(
            matches!(err, ConfigError::Parse { .. }) && err.to_string().contains("nv12"),
            "{err}"
        );
        let no_dir = with("source = \"socket\"", "source = \"replay\"").replacen(
            "replay_dir = \"recording\"\n",
            "",
            1,
        );
        assert_eq!(invalid_field(&no_dir), "frames.replay_dir");
        assert_eq!(
            invalid_field(&with("\nperiod_ms = 100", "\nperiod_ms = 0")),
            "status.period_ms"
        );
    }

    const ROBOT: &str = include_str!("../../../config/firmware.robot.toml");

    #[test]
    fn robot_config_is_monotonic_on_can0_and_requires_the_odrive_watchdog() {
        let text = if v4l2::BUILT {
            ROBOT.to_string()
        } else {
            // Without the camera feature the robot config names the missing feature.
            let err = parse(ROBOT).unwrap_err().to_string();
            assert!(err.contains("frames.source") && err.contains("--features v4l2"), "{err}");
            ROBOT.replacen("source = \"v4l2\"", "source = \"none\"", 1)
        };
        // validated for a firmware built with the camera, it is fine whatever this build has
        let with_camera = Config::parse_for(ROBOT, Path::new("/etc/omnidrive/firmware.toml"), Features { v4l2: true });
        assert_eq!(with_camera.unwrap().frames.source, FrameSourceKind::V4l2);
        let c = parse(&text).unwrap();
        assert_eq!((c.can.interface.as_str(), c.clock.mode), ("can0", ClockMode::Monotonic));
        let s = c.supervisor_config();
        assert!(s.require_odrive_watchdog);
        assert_eq!(s.odrive_watchdog_us, 200_000);
        assert!(!c.control_config(None).lockstep);
    }

    #[test]
    fn lockstep_is_refused_on_a_real_bus_unless_allowed() {
        let on_can0 = with("interface = \"vcan0\"", "interface = \"can0\"");
        assert_eq!(invalid_field(&on_can0), "clock.mode");
        let msg = parse(&on_can0).unwrap_err().to_string();
        assert!(msg.contains("monotonic") && msg.contains("allow_lockstep_on_real_bus"), "{msg}");
        let allowed = on_can0.replacen("mode = \"lockstep\"", "mode = \"lockstep\"\nallow_lockstep_on_real_bus = true", 1);
        assert!(parse(&allowed).is_ok());
        for iface in ["vcan0", "vcan12", "fake"] {
            assert!(parse(&with("interface = \"vcan0\"", &format!("interface = \"{iface}\""))).is_ok(), "{iface}");
        }
        let monotonic_can0 = on_can0.replacen("mode = \"lockstep\"", "mode = \"monotonic\"", 1);
        let mut c = parse(&monotonic_can0).unwrap();
        // The command line can switch the clock after loading: checked again.
        c.clock.mode = ClockMode::Lockstep;
        assert!(c.check_clock_for_bus(Path::new("cli")).is_err());
        assert_eq!(
            invalid_field(&with("max_sync_step_ms = 1000", "max_sync_step_ms = 5")),
            "clock.max_sync_step_ms"
        );
        assert_eq!(
            invalid_field(&with("max_stalled_syncs = 3", "max_stalled_syncs = 0")),
            "clock.max_stalled_syncs"
        );
        let c = parse(EXAMPLE).unwrap();
        assert_eq!((c.clock.sync_timeout_ms, c.clock.max_stalled_syncs), (30_000, 3));
    }

    #[test]
    fn endpoint_tables_from_the_config_reach_the_supervisor() {
        let t = "stop_retry_max_ms = 1000\n[[supervisor.odrive_endpoints]]\nfw_version = \"0.6.10-1\"\nhw_version = \"4.4.58\"\nwatchdog_timeout = 300\nenable_watchdog = 301\nwatchdog_feed = 302\n";
        let text = with("stop_retry_max_ms = 1000\n", t);
        let c = parse(&text).unwrap();
        let table = c.supervisor_config().odrive_endpoints[0].unwrap();
        assert_eq!((table.firmware, table.hardware), (Triple(0, 6, 10), Triple(4, 4, 58)));
        assert_eq!(table.ids.enable_watchdog, 301);
        let bad = text.replacen("\"4.4.58\"", "\"pro\"", 1);
        assert_eq!(invalid_field(&bad), "supervisor.odrive_endpoints[0]");
        assert_eq!(
            invalid_field(&with("odrive_watchdog_ms = 200", "odrive_watchdog_ms = 5")),
            "supervisor.odrive_watchdog_ms"
        );
    }

    #[test]
    fn syntax_unknown_and_missing_keys_are_parse_errors_with_the_key() {
        let err = parse(&with("[can]", "[can]\nbogus = 1")).unwrap_err();
        assert!(
            matches!(err, ConfigError::Parse { .. }) && err.to_string().contains("bogus"),
            "{err}"
        );
        let err = parse(&with("interface = \"vcan0\"", "")).unwrap_err();
        assert!(err.to_string().contains("interface"), "{err}");
        let err = parse("[can\n").unwrap_err();
        assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
        let err = parse(&with("mode = \"lockstep\"", "mode = \"sometimes\"")).unwrap_err();
        assert!(
            err.to_string().contains("sometimes") || err.to_string().contains("variant"),
            "{err}"
        );
        let err = Config::load(Path::new("/nonexistent/omnidrive.toml")).unwrap_err();
        assert!(
            matches!(err, ConfigError::Read { .. }) && err.to_string().contains("/nonexistent"),
            "{err}"
        );
    }
}
