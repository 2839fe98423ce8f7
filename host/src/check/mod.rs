//! What a model is held to before it runs: Theorem 1 and the physical reading of a
//! model (`report`), the delay-aware check of the sampled loop (`delay_check`), the
//! robot loops it models (`loop_settings`), and a model held to that check, component
//! by component (`capping`).

pub mod capping;
pub mod delay_check;
pub mod loop_settings;
pub mod report;
