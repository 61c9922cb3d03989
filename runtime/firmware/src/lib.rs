//! # omnidrive-firmware
//!
//! The robot's Linux firmware around [`omnidrive_runtime`]'s `no_std` control core: std
//! lives only at the edges (CAN transport, camera frames, clock, config, signals, model
//! files); the loop in between allocates nothing after start-up.
//!
//! * [`frame_header`] — the versioned camera-frame header of the simulator socket and
//!   of replay recordings;
//! * [`frame_source`] — [`FrameSource`](frame_source::FrameSource): Unix socket, replay
//!   directory, in-process slot;
//! * [`transport`] — [`Transport`](transport::Transport): SocketCAN and an in-process bus;
//! * [`clock`] — monotonic time or lockstep virtual time;
//! * [`config`] — the TOML configuration, validated at start-up;
//! * [`model`] — blob verification, A/B slots, the model [`Policy`](omnidrive_runtime::control::Policy);
//! * [`readiness`] — waiting on the bus, the camera and the next tick at once;
//! * [`realtime`] — `[realtime]`: `mlockall`, `SCHED_FIFO`, CPU affinity, stack pre-faulting;
//! * [`runner`] — the main loop around [`ControlLoop`](omnidrive_runtime::control::ControlLoop);
//! * [`shutdown`] — SIGTERM/SIGINT → zero setpoints, axes IDLE, exit 0;
//! * [`app`] — start-up from a [`Config`](config::Config).
#![warn(missing_docs)]

pub mod app;
pub mod clock;
pub mod config;
pub mod frame_header;
pub mod frame_source;
pub mod model;
pub mod readiness;
pub mod realtime;
pub mod runner;
pub mod shutdown;
pub mod transport;
