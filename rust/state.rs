//! The state vector's layout, shared by the mount and the damper models
//! (kept apart from both so neither imports the other for it).

use nalgebra::SVector;

/// State layout: positions and velocities, the damper's lagged command, up
/// to four internal damper states (Bouc–Wen's y, z, filtered voltage and the
/// relative displacement its z was last advanced to), and the MR spring's
/// lagged stiffness command.
pub const STATE_LEN: usize = 10;
pub type State = SVector<f64, STATE_LEN>;
pub const Z1: usize = 0;
pub const V1: usize = 1;
pub const Z2: usize = 2;
pub const V2: usize = 3;
pub const LAG: usize = 4;
pub const DAMPER0: usize = 5;
/// The MR spring's lagged stiffness command u_k (rust/spring.rs).
pub const K_LAG: usize = 9;
