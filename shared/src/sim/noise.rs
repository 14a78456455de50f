//! Surveillance noise (docs/model.md, Realistic traffic): what every flight perceives of
//! the others is their true state plus independent Gaussian errors per axis, fresh each
//! step, drawn from the episode's own random stream. Separation, conflicts, reward and
//! metrics keep the true state.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::env::Flight;

/// The perceived state of every flight, redrawn each step.
#[derive(Debug, Clone)]
pub struct Surveillance {
    pos_sd_m: f64,
    vel_sd_mps: f64,
    rng: ChaCha8Rng,
    seen: Vec<Flight>,
}

/// A standard normal draw (Box-Muller; two uniforms per draw keeps the stream simple).
fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl Surveillance {
    /// Errors of `pos_sd_m` (m) and `vel_sd_mps` (m/s) standard deviation per axis.
    pub fn new(pos_sd_m: f64, vel_sd_mps: f64) -> Self {
        Self {
            pos_sd_m,
            vel_sd_mps,
            rng: rand::SeedableRng::seed_from_u64(0),
            seen: Vec::new(),
        }
    }

    /// Whether any error is drawn.
    pub fn is_on(&self) -> bool {
        self.pos_sd_m > 0.0 || self.vel_sd_mps > 0.0
    }

    /// Starts an episode with its own stream.
    pub fn reset(&mut self, rng: ChaCha8Rng, n: usize) {
        self.rng = rng;
        self.seen.clear();
        self.seen.reserve(n);
    }

    /// Draws this step's perceived states of the active flights `active` (ascending ids).
    pub fn observe(&mut self, flights: &[Flight], active: &[u32]) {
        if !self.is_on() {
            return;
        }
        if self.seen.len() != flights.len() {
            self.seen.clear();
            self.seen.extend_from_slice(flights);
        }
        for &i in active {
            let mut s = flights[i as usize];
            s.pos.x += self.pos_sd_m * standard_normal(&mut self.rng);
            s.pos.y += self.pos_sd_m * standard_normal(&mut self.rng);
            s.vel.x += self.vel_sd_mps * standard_normal(&mut self.rng);
            s.vel.y += self.vel_sd_mps * standard_normal(&mut self.rng);
            s.speed_mps = s.vel.norm();
            s.track_rad = crate::geometry::bearing_rad(crate::geometry::Vec2::default(), s.vel);
            self.seen[i as usize] = s;
        }
    }

    /// Flight `i` as perceived (only meaningful while `is_on`).
    pub fn seen(&self, i: usize) -> &Flight {
        &self.seen[i]
    }

    /// Every flight as perceived (only meaningful while `is_on`).
    pub fn seen_all(&self) -> &[Flight] {
        &self.seen
    }
}
