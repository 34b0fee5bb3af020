//! Cost: the cycle model of the kernels and transfers (fitted to GVSoC), energy and operating
//! points, the estimate of a plan, the fits of both models, and the operating-point sweep.

pub mod cycles;
pub mod energy;
pub mod estimate;
pub mod fit;
pub mod fit_cycles;
pub mod lstsq;
pub mod operating_point;
pub mod sweep;

pub use cycles::*;
