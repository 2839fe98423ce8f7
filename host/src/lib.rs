//! The cell PC's library behind `pegctl`: the HDD stream and demonstration logs
//! (`hdd`, `record`), the learning steps (`learn`) and the one chain from logs to a
//! model file (`chain`), model files (`model`) and what a model is held to before it
//! runs (`check`: Theorem 1's report, the delay-aware check of the sampled loop, the
//! loops it models, and capping a model to that check), the Mini45 (`sensor`), the
//! FANUC link (`stream_motion`) and the insertion controller (`controller`), whose cell
//! file is checked as the virtual cell's is (`config_file`). The command line (`src/cli/`) sits above it.
#![deny(missing_docs)]

pub mod chain;
pub mod check;
pub mod config_file;
pub mod controller;
pub mod hdd;
pub mod identify;
pub mod learn;
pub mod model;
pub mod parallel;
pub mod plot;
pub mod record;
pub mod sensor;
pub mod stream_motion;
