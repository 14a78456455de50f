//! Exploration schedule of thesis eq. 1.13:
//! `eps(n) = eps_min + (eps_max - eps_min) * exp(-decay * n)`, with `n` the
//! number of environment steps taken so far.

use serde::{Deserialize, Serialize};

use super::DqnError;

/// Exponentially decaying epsilon for epsilon-greedy exploration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpsilonSchedule {
    /// Floor approached as `n` grows.
    pub min: f64,
    /// Value at `n = 0`.
    pub max: f64,
    /// Decay rate per environment step.
    pub decay: f64,
}

impl Default for EpsilonSchedule {
    /// The thesis schedule: from 1 down to 0.1 with decay 1e-4.
    fn default() -> Self {
        Self {
            min: 0.1,
            max: 1.0,
            decay: 1e-4,
        }
    }
}

impl EpsilonSchedule {
    /// Checks `0 <= min <= max <= 1` and a finite, non-negative decay.
    pub fn validate(&self) -> Result<(), DqnError> {
        if !(0.0 <= self.min && self.min <= self.max && self.max <= 1.0) {
            return Err(DqnError::Config(format!(
                "epsilon needs 0 <= eps_min ({}) <= eps_max ({}) <= 1",
                self.min, self.max
            )));
        }
        if !(self.decay >= 0.0 && self.decay.is_finite()) {
            return Err(DqnError::Config(format!(
                "eps_decay {} must be finite and >= 0",
                self.decay
            )));
        }
        Ok(())
    }

    /// Epsilon after `env_steps` environment steps.
    pub fn value(&self, env_steps: u64) -> f64 {
        self.min + (self.max - self.min) * (-self.decay * env_steps as f64).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_values() {
        let e = EpsilonSchedule::default();
        assert_eq!(e.value(0), 1.0);
        // exp(-1) at n = 1 / decay.
        assert!((e.value(10_000) - (0.1 + 0.9 * (-1.0f64).exp())).abs() < 1e-12);
        assert!((e.value(10_000) - 0.431_091_8).abs() < 1e-6);
        assert!((e.value(50_000) - 0.106_064_2).abs() < 1e-6);
        assert!((e.value(u64::MAX) - 0.1).abs() < 1e-12);
        let mut last = 2.0;
        for n in (0..100_000).step_by(997) {
            let v = e.value(n);
            assert!(v < last && (0.1..=1.0).contains(&v));
            last = v;
        }
    }

    #[test]
    fn rejects_inverted_bounds() {
        assert!(
            EpsilonSchedule {
                min: 0.5,
                max: 0.4,
                decay: 1e-4
            }
            .validate()
            .is_err()
        );
        assert!(
            EpsilonSchedule {
                min: 0.1,
                max: 1.0,
                decay: -1.0
            }
            .validate()
            .is_err()
        );
        EpsilonSchedule::default().validate().unwrap();
    }
}
