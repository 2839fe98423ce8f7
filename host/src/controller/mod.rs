//! The insertion controller (`pegctl run`, and `pegctl demo` in the virtual cell):
//! the admittance loop ([`insertion`]), the safety supervisor ([`supervisor`]) and the
//! Stream Motion trial around them ([`trial`]); for a real cell, its configuration file
//! ([`config`]), the 1 kHz sensor poller ([`poller`]), real-time scheduling
//! ([`realtime`]), the stop on SIGINT/SIGTERM
//! ([`interrupt`]), supervised moves outside a trial ([`guarded`]) and `pegctl run`
//! itself ([`run`]).
//! docs/controller.md says how it works.

pub mod config;
pub mod guarded;
pub mod insertion;
pub mod interrupt;
pub mod poller;
pub mod realtime;
pub mod run;
pub mod search;
pub mod sensor;
pub mod supervisor;
pub mod timing;
pub mod trial;

pub use insertion::{
    ContactStats, CycleRecord, FeedSchedule, Insertion, InsertionSettings, Outcome,
    STREAM_MOTION_JERK, Step, TORQUE_LEVEL_JERK,
};
pub use poller::{Poller, PollerStats};
pub use search::{Search, SearchSettings};
pub use sensor::PollOnDemand;
pub use supervisor::{
    LawError, PollError, SensorFault, SensorSample, SetupError, StartPose, StartPoseError,
    StopReason, Supervisor, SupervisorLimits,
};
pub use timing::CycleTiming;
pub use trial::{
    Motion, Reported, SampleSource, TrialLogError, TrialReport, run_trial, run_trial_on,
};
