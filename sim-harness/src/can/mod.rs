//! Virtual motor controllers on a CAN bus.
pub mod bus;
pub mod odrive;

pub use bus::{BusError, CanBus, InProcBus, InProcEndpoint};
pub use odrive::{Faults, OdriveConfig, OdriveRig, OdriveStats, VirtualOdrive};
