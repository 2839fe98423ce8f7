//! Peg-in-hole contact physics for the virtual cell, in f64.
//!
//! - [`geometry`]: the chamfered peg and bore as exact solids of revolution;
//! - [`contact`]: edge-circle contacts found on the exact signed distances;
//! - [`sim`]: the peg as a rigid body held by the flange through the compliance of
//!   grasp, sensor and robot; compliant Hunt–Crossley normal contact with Coulomb
//!   stick/slip friction; the robot as a stiff, non-backdrivable position servo, or
//! - [`arm`]: as a dynamic arm end under a torque-level Cartesian velocity PI;
//! - [`rotation`]: the small rotations of one substep, fast.

pub mod arm;
pub mod contact;
pub mod geometry;
pub mod rotation;
pub mod sim;
