//! # omnidrive-wheel-control
//!
//! Everything between "the policy chose an action" and "three CAN frames go out",
//! without `std` and without `alloc`, so the same code runs in the Linux firmware,
//! in the simulator and on a microcontroller:
//!
//! * robot geometry as data and omni-wheel kinematics (nalgebra fixed-size matrices),
//! * odometry from encoder estimates,
//! * discrete/continuous motion commands, step and velocity mode, wheel limits,
//! * the ODrive CANSimple codec and the firmware's own messages,
//! * the safety supervisor (arming, deadman, heartbeat loss, e-stop).
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod geometry;
pub mod kinematics;
pub mod odometry;
pub mod limits;
pub mod motion;
pub mod cansimple;
pub mod odrive_endpoints;
pub mod protocol;
pub mod supervisor;
pub mod time;
