//! Evaluation: geometry and pose metrics, photo fidelity of a scene, and synthetic RGB-D frames
//! with exact truth to measure the stages against.

pub mod fidelity;
pub mod metrics;
pub mod synthetic;
