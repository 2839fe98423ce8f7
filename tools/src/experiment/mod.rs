//! The paper's experiment in the virtual cell: the simulated person (`demonstrator`),
//! teaching from their demonstrations (`teach`), insertion trials with fault injection
//! (`trials`), Table I (`demo`, `pegctl demo`), the cell against the paper's one measured
//! trial (`calibration`) and what limits tilt at the bore's entrance (`tilt`).

pub mod calibration;
pub mod demo;
pub mod demonstrator;
pub mod teach;
pub mod tilt;
pub mod trials;
