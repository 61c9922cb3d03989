//! # omnidrive-sim
//!
//! The OmniRobot world of robotics-rl-srl re-built for hardware-in-the-loop tests:
//! tasks and rewards, a camera renderer, virtual ODrive motor controllers on a CAN
//! bus, oracle teachers and the dataset writer.
