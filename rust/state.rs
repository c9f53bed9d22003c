//! The state vector's layout, shared by the mount and the damper models
//! (kept apart from both so neither imports the other for it).

use nalgebra::SVector;

/// State layout: positions and velocities, the damper's lagged command, and
/// up to three internal damper states (Bouc–Wen's y, z and filtered voltage).
pub const STATE_LEN: usize = 8;
pub type State = SVector<f64, STATE_LEN>;
pub const Z1: usize = 0;
pub const V1: usize = 1;
pub const Z2: usize = 2;
pub const V2: usize = 3;
pub const LAG: usize = 4;
pub const DAMPER0: usize = 5;
