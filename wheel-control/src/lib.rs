#![doc = include_str!("../README.md")]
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
pub mod bus_fault;
pub mod supervisor;
pub mod time;
