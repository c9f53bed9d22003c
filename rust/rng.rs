//! Keyed random streams. Every draw of a scenario comes from ChaCha8 seeded by
//! the scenario's disturbance seed (a function of run.seed and the replicate
//! only) and a fixed stream number per purpose, so nothing depends on worker
//! count, chunking or order of completion.

use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;

/// Stream numbers: one per consumer of randomness.
pub const STREAM_DISTURBANCE: u64 = 1;
pub const STREAM_SENSOR_NOISE: u64 = 2;
pub const STREAM_FORCE: u64 = 3;

pub fn keyed(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}
