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
//! * [`config`] — the TOML configuration, validated at start-up.
#![warn(missing_docs)]

pub mod clock;
pub mod config;
pub mod frame_header;
pub mod frame_source;
pub mod transport;
