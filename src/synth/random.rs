//! Seeded randomness for synthetic data: every generator takes its own stream derived from
//! the sequence seed, so adding one never changes the others.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The random stream for one purpose (`stream` names it) of a seeded sequence.
#[must_use]
pub fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// A standard normal sample (Box–Muller).
pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
