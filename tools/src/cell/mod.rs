//! The virtual cell's model: the peg-hole physics (`physics`), the robot profiles that
//! turn the controller's twist into motion (`robot`), the wiring of the physics to the
//! simulated devices (`wiring`), where a trial starts (`misalignment`), and the cell in a file (`cell_file`,
//! `tools/cells/*.toml`).

pub mod cell_file;
pub mod misalignment;
pub mod physics;
pub mod robot;
pub mod wiring;
