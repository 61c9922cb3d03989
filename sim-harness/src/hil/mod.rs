//! Hardware-in-the-loop: the simulator side of the bus the firmware drives.
//!
//! The firmware (in-process [`link::InProcessFirmware`] or the `omnidrive-firmware`
//! binary, [`link::ExternalFirmware`]) talks CANSimple to three virtual ODrives
//! (`omnidrive-virtual-odrive`: factory defaults, watchdog off until the firmware sets it,
//! faults injected around them) that turn its setpoints into wheel motion; the physical robot ([`plant`])
//! integrates that motion into the ground pose the task scores ([`episode`]); the
//! simulator owns virtual time and puts `Fw_Time_Sync` on the bus every tick ([`sim`]).
//! Faults are injected and stop latencies measured in virtual time ([`scenario`]).
//!
//! ```text
//! sim: axes report ─► Fw_Time_Sync ─► firmware tick ─► Set_Input_Vel ×3 ─► axes ─► plant ─► reward
//! ```

pub mod camera_link;
pub mod episode;
pub mod failure;
pub mod link;
pub mod model;
pub mod plant;
pub mod realtime;
pub mod report_png;
pub mod scenario;
pub mod session;
pub mod soak;
pub mod sim;

pub use failure::{HilError, HilResult};
pub use sim::{FirmwareSide, HilConfig, HilSim, TickSeen};

/// The firmware crate the HIL drives (re-exported so the host CLI and the tests use the
/// same types without a second dependency line).
pub use omnidrive_firmware as firmware;
