//! Adam with bias correction, step for step the update PyTorch's
//! `torch.optim.Adam` (no weight decay, no AMSGrad) applies, on a flat
//! parameter slice.

use serde::{Deserialize, Serialize};

use super::NnError;

/// Adam hyperparameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdamConfig {
    /// Learning rate (step size). Default 1e-4 (thesis Table 4.3).
    pub lr: f64,
    /// Decay rate of the first-moment (mean gradient) estimate. Default 0.9.
    pub beta1: f64,
    /// Decay rate of the second-moment (squared gradient) estimate. Default 0.999.
    pub beta2: f64,
    /// Term added to the denominator so tiny second moments do not blow the step up. Default 1e-8.
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

impl AdamConfig {
    /// Checks every hyperparameter is in its valid range.
    pub fn validate(&self) -> Result<(), NnError> {
        let bad =
            |what: &str, v: f64| Err(NnError::InvalidHyperparameter(format!("adam {what} = {v}")));
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("lr", self.lr);
        }
        if !(0.0..1.0).contains(&self.beta1) {
            return bad("beta1", self.beta1);
        }
        if !(0.0..1.0).contains(&self.beta2) {
            return bad("beta2", self.beta2);
        }
        if !(self.eps > 0.0 && self.eps.is_finite()) {
            return bad("eps", self.eps);
        }
        Ok(())
    }
}

/// Adam optimiser state for one flat parameter vector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "AdamData")]
pub struct Adam {
    config: AdamConfig,
    /// Steps taken so far; the bias corrections depend on it.
    t: u64,
    /// First-moment estimate per parameter.
    m: Vec<f32>,
    /// Second-moment estimate per parameter.
    v: Vec<f32>,
}

/// Unchecked wire form of [`Adam`], validated on deserialisation.
#[derive(Deserialize)]
struct AdamData {
    config: AdamConfig,
    t: u64,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl TryFrom<AdamData> for Adam {
    type Error = NnError;

    fn try_from(d: AdamData) -> Result<Self, NnError> {
        d.config.validate()?;
        if d.m.len() != d.v.len() {
            return Err(NnError::Corrupt(format!(
                "adam moments differ in length ({} vs {})",
                d.m.len(),
                d.v.len()
            )));
        }
        Ok(Self {
            config: d.config,
            t: d.t,
            m: d.m,
            v: d.v,
        })
    }
}

impl Adam {
    /// Fresh optimiser state (zero moments) for `num_params` parameters.
    pub fn new(num_params: usize, config: AdamConfig) -> Result<Self, NnError> {
        config.validate()?;
        Ok(Self {
            config,
            t: 0,
            m: vec![0.0; num_params],
            v: vec![0.0; num_params],
        })
    }

    /// The hyperparameters.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// Number of parameters this state is for.
    pub fn num_params(&self) -> usize {
        self.m.len()
    }

    /// One Adam step: `params -= lr_t * m_hat / (sqrt(v_hat) + eps)` with
    /// PyTorch's bias correction (eps added after dividing by sqrt(1 - beta2^t)).
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) -> Result<(), NnError> {
        let n = self.m.len();
        if params.len() != n {
            return Err(NnError::ParamLength {
                expected: n,
                got: params.len(),
            });
        }
        if grads.len() != n {
            return Err(NnError::ParamLength {
                expected: n,
                got: grads.len(),
            });
        }
        let step = self.begin_step();
        step.apply(params, grads, &mut self.m, &mut self.v);
        Ok(())
    }

    /// Starts one Adam step (counts it and fixes its bias corrections) for a caller
    /// that applies it range by range, e.g. from several threads: applying it to
    /// every parameter once gives exactly [`Adam::step`].
    pub fn begin_step(&mut self) -> AdamStep {
        self.t += 1;
        let c = &self.config;
        // Scalars in f64 as PyTorch computes them in Python floats; the
        // per-parameter arithmetic is f32 like its tensors.
        let t = i32::try_from(self.t).unwrap_or(i32::MAX);
        let bc1 = 1.0 - c.beta1.powi(t);
        let bc2_sqrt = (1.0 - c.beta2.powi(t)).sqrt();
        let step_size = (c.lr / bc1) as f32;
        AdamStep(Coefficients {
            b1: c.beta1 as f32,
            b2: c.beta2 as f32,
            omb1: (1.0 - c.beta1) as f32,
            omb2: (1.0 - c.beta2) as f32,
            eps: c.eps as f32,
            step_size,
            bc2_sqrt: bc2_sqrt as f32,
        })
    }

    /// The first and second moment estimates, for [`AdamStep::apply`] by range.
    pub fn moments_mut(&mut self) -> (&mut [f32], &mut [f32]) {
        (&mut self.m, &mut self.v)
    }
}

/// One Adam step's coefficients, from [`Adam::begin_step`].
#[derive(Clone, Copy, Debug)]
pub struct AdamStep(Coefficients);

impl AdamStep {
    /// Updates `params` (and their moments `m`, `v`) from `grads`, all the same
    /// length: any range of the whole vector, with the same bits as a whole step.
    pub fn apply(&self, params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32]) {
        let n = params.len();
        assert!(
            grads.len() == n && m.len() == n && v.len() == n,
            "adam range lengths"
        );
        let k = &self.0;
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            unsafe { update_avx512(k, params, grads, m, v) };
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { update_avx2(k, params, grads, m, v) };
            return;
        }
        update(k, params, grads, m, v);
    }
}

/// Per-step scalars of the Adam update, in f32.
#[derive(Clone, Copy, Debug)]
struct Coefficients {
    b1: f32,
    b2: f32,
    omb1: f32,
    omb2: f32,
    eps: f32,
    step_size: f32,
    bc2_sqrt: f32,
}

/// The element-wise Adam update. Each parameter's arithmetic is the same IEEE
/// sequence whatever vector width the compiler picks, so every build gives
/// bit-identical parameters.
#[inline(always)]
fn update(k: &Coefficients, params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32]) {
    // Square root and divisions bound this loop. Once 1 - beta2^t rounds to 1 in f32
    // (after ~17k steps at beta2 = 0.999), dividing by its root changes no bit, so
    // that division is skipped: same results, a third less divider work.
    if k.bc2_sqrt == 1.0 {
        update_with::<false>(k, params, grads, m, v);
    } else {
        update_with::<true>(k, params, grads, m, v);
    }
}

#[inline(always)]
fn update_with<const BIAS2: bool>(
    k: &Coefficients,
    params: &mut [f32],
    grads: &[f32],
    m: &mut [f32],
    v: &mut [f32],
) {
    for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m).zip(v) {
        *m = k.b1 * *m + k.omb1 * g;
        *v = k.b2 * *v + k.omb2 * g * g;
        // Same grouping as PyTorch: denom = sqrt(v) / sqrt(bc2) + eps, p -= lr_t * (m / denom).
        let root = if BIAS2 {
            v.sqrt() / k.bc2_sqrt
        } else {
            v.sqrt()
        };
        let denom = root + k.eps;
        *p -= k.step_size * (*m / denom);
    }
}

/// Defines `$name`: [`update`] compiled with the CPU features `$features`, so the
/// square roots and divisions that dominate run on wider vectors. One body for every
/// build, so the parameters stay bit-identical across them.
macro_rules! update_with_features {
    ($(#[$doc:meta])* $name:ident, $features:literal) => {
        $(#[$doc])*
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        unsafe fn $name(
            k: &Coefficients,
            params: &mut [f32],
            grads: &[f32],
            m: &mut [f32],
            v: &mut [f32],
        ) {
            update(k, params, grads, m, v);
        }
    };
}

update_with_features!(
    /// [`update`] compiled for AVX2: 8-lane vectors do the square roots and divisions
    /// at twice the SSE2 rate. No FMA is enabled, so the results match the portable
    /// build exactly.
    ///
    /// # Safety
    /// The CPU must support AVX2. (An `unsafe fn` because safe `#[target_feature]`
    /// functions need Rust 1.86, newer than the crate's MSRV.)
    update_avx2,
    "avx2"
);

update_with_features!(
    /// [`update`] compiled for AVX-512F: 16 lanes per square root and division. As for
    /// AVX2, no FMA contraction happens (Rust never contracts), so the parameters are
    /// bit-identical to the other builds.
    ///
    /// # Safety
    /// The CPU must support AVX-512F.
    update_avx512,
    "avx512f"
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_each_parameter_by_lr_against_its_gradient_sign() {
        // After one step m_hat = g and v_hat = g^2, so the update is lr * g / (|g| + eps).
        let mut adam = Adam::new(
            3,
            AdamConfig {
                lr: 0.1,
                ..AdamConfig::default()
            },
        )
        .unwrap();
        let mut p = [1.0f32, -2.0, 0.5];
        adam.step(&mut p, &[0.5, -3.0, 0.0]).unwrap();
        assert!((p[0] - 0.9).abs() < 1e-6);
        assert!((p[1] - -1.9).abs() < 1e-6);
        assert_eq!(p[2], 0.5);
        assert_eq!(adam.steps(), 1);
    }

    #[test]
    fn matches_hand_computed_sequence() {
        let (lr, b1, b2, eps) = (0.01f64, 0.9f64, 0.999f64, 1e-8f64);
        let mut adam = Adam::new(
            2,
            AdamConfig {
                lr,
                beta1: b1,
                beta2: b2,
                eps,
            },
        )
        .unwrap();
        let grads = [
            [0.5f64, -1.0],
            [-1.0, 0.25],
            [2.0, 0.0],
            [0.1, -0.3],
            [0.0, 4.0],
        ];
        let mut p = [1.0f32, -1.0];
        let (mut rp, mut m, mut v) = ([1.0f64, -1.0], [0.0f64; 2], [0.0f64; 2]);
        for (t, g) in grads.iter().enumerate() {
            let t = t as i32 + 1;
            for i in 0..2 {
                m[i] = b1 * m[i] + (1.0 - b1) * g[i];
                v[i] = b2 * v[i] + (1.0 - b2) * g[i] * g[i];
                let m_hat = m[i] / (1.0 - b1.powi(t));
                let v_hat = v[i] / (1.0 - b2.powi(t));
                rp[i] -= lr * m_hat / (v_hat.sqrt() + eps);
            }
            adam.step(&mut p, &[g[0] as f32, g[1] as f32]).unwrap();
            for i in 0..2 {
                assert!(
                    (f64::from(p[i]) - rp[i]).abs() < 1e-6,
                    "step {t} param {i}: {} vs {}",
                    p[i],
                    rp[i]
                );
            }
        }
        // Spot values worked out by hand for parameter 0: 1 -> 0.99 -> 0.993661.
        let mut a = Adam::new(
            1,
            AdamConfig {
                lr,
                beta1: b1,
                beta2: b2,
                eps,
            },
        )
        .unwrap();
        let mut q = [1.0f32];
        a.step(&mut q, &[0.5]).unwrap();
        assert!((q[0] - 0.99).abs() < 1e-6);
        a.step(&mut q, &[-1.0]).unwrap();
        // m = -0.055, v = 0.00124975, m_hat = -0.289474, v_hat = 0.625188.
        assert!((q[0] - (0.99 + 0.01 * 0.289_473_7 / 0.790_688_6)).abs() < 1e-6);
    }

    #[test]
    fn rejects_wrong_lengths_and_bad_hyperparameters() {
        let mut adam = Adam::new(2, AdamConfig::default()).unwrap();
        assert_eq!(
            adam.step(&mut [0.0; 3], &[0.0; 2]),
            Err(NnError::ParamLength {
                expected: 2,
                got: 3
            })
        );
        assert_eq!(
            adam.step(&mut [0.0; 2], &[0.0; 1]),
            Err(NnError::ParamLength {
                expected: 2,
                got: 1
            })
        );
        assert_eq!(adam.steps(), 0);
        assert!(
            Adam::new(
                1,
                AdamConfig {
                    beta1: 1.0,
                    ..AdamConfig::default()
                }
            )
            .is_err()
        );
        assert!(
            Adam::new(
                1,
                AdamConfig {
                    lr: -1.0,
                    ..AdamConfig::default()
                }
            )
            .is_err()
        );
    }

    #[test]
    fn serde_round_trip_is_exact() {
        let mut adam = Adam::new(4, AdamConfig::default()).unwrap();
        let mut p = [0.1f32, 0.2, 0.3, 0.4];
        adam.step(&mut p, &[0.3, -0.1, 0.7, 1e-3]).unwrap();
        let cfg = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(&adam, cfg).unwrap();
        let (back, _): (Adam, _) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        assert_eq!(back, adam);
        let (mut p1, mut p2) = (p, p);
        adam.step(&mut p1, &[1.0, 2.0, 3.0, 4.0]).unwrap();
        let mut back = back;
        back.step(&mut p2, &[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!(p1.map(f32::to_bits), p2.map(f32::to_bits));
    }

    #[test]
    fn every_vector_width_gives_the_portable_bits() {
        let n = 1000;
        let grads: Vec<f32> = (0..n)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) * 1e-3)
            .collect();
        let k = Coefficients {
            b1: 0.9,
            b2: 0.999,
            omb1: 0.1,
            omb2: 0.001,
            eps: 1e-8,
            step_size: 1e-3,
            bc2_sqrt: 0.05,
        };
        let run = |f: Update<'_>| -> Bits {
            let (mut p, mut m, mut v) = (vec![0.5f32; n], vec![0.01f32; n], vec![1e-4f32; n]);
            for _ in 0..3 {
                f(&mut p, &mut m, &mut v);
            }
            [p, m, v].map(|x| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>())
        };
        for bc2_sqrt in [0.05f32, 1.0] {
            let k = Coefficients { bc2_sqrt, ..k };
            check_widths(&k, &grads, &run);
        }
        // Dividing by a root of exactly 1 is the identity, so skipping it moves no bit.
        let one = Coefficients { bc2_sqrt: 1.0, ..k };
        let skipped = run(&|p, m, v| update_with::<false>(&one, p, &grads, m, v));
        let divided = run(&|p, m, v| update_with::<true>(&one, p, &grads, m, v));
        assert_eq!(skipped, divided);
    }

    type Bits = [Vec<u32>; 3];
    /// One Adam update on (params, m, v).
    type Update<'a> = &'a dyn Fn(&mut [f32], &mut [f32], &mut [f32]);

    fn check_widths(k: &Coefficients, grads: &[f32], run: &dyn Fn(Update<'_>) -> Bits) {
        let portable = run(&|p, m, v| update(k, p, grads, m, v));
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: AVX2 checked just above.
                let avx2 = run(&|p, m, v| unsafe { update_avx2(k, p, grads, m, v) });
                assert_eq!(avx2, portable);
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: AVX-512F checked just above.
                let avx512 = run(&|p, m, v| unsafe { update_avx512(k, p, grads, m, v) });
                assert_eq!(avx512, portable);
            }
        }
    }
}
