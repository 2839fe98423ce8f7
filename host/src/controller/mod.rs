//! The insertion controller (`pegctl run`, and `pegctl demo` in the virtual cell):
//! the admittance loop ([`insertion`]), the safety supervisor ([`supervisor`]) and the
//! Stream Motion trial around them ([`trial`]). docs/controller.md says how it works.

pub mod config;
pub mod insertion;
pub mod poller;
pub mod sensor;
pub mod supervisor;
pub mod trial;

pub use insertion::{ContactStats, CycleRecord, Insertion, InsertionSettings, Outcome, Step};
pub use poller::{Poller, PollerStats};
pub use sensor::PollOnDemand;
pub use supervisor::{SensorFault, SensorSample, StopReason, Supervisor, SupervisorLimits};
pub use trial::{TrialReport, WrenchSource, run_trial};
