//! Huber (smooth L1) loss on the TD error, matching PyTorch's
//! `smooth_l1_loss(reduction = "mean")`, applied only to the Q-value of the
//! action each sample actually took.

use super::NnError;

/// Smooth L1 of `x`: `0.5 x^2 / beta` inside `|x| < beta`, `|x| - 0.5 beta`
/// outside; `beta = 0` is plain L1.
pub fn huber(x: f32, beta: f32) -> f32 {
    let a = x.abs();
    if a < beta {
        0.5 * x * x / beta
    } else {
        a - 0.5 * beta
    }
}

/// Derivative of [`huber`] with respect to `x`: `x / beta` clamped to [-1, 1].
pub fn huber_grad(x: f32, beta: f32) -> f32 {
    if x.abs() < beta { x / beta } else { x.signum() }
}

/// Mean Huber loss between `q[actions[j], j]` and `targets[j]` over the batch,
/// where `q` is an `outputs x n` column-major matrix (`n = actions.len()`).
///
/// Writes dLoss/dq into `grad` (same shape as `q`): zero everywhere except the
/// selected entries, because the other actions' Q-values do not enter the loss.
pub fn huber_selected(
    q: &[f32],
    outputs: usize,
    actions: &[u8],
    targets: &[f32],
    beta: f32,
    grad: &mut [f32],
) -> Result<f32, NnError> {
    selected(q, outputs, actions, targets, None, beta, grad)
}

/// [`huber_selected`] with sample `j`'s loss (and gradient) scaled by `weights[j]`:
/// the importance-sampling correction of prioritised replay. Weights of 1 give
/// exactly [`huber_selected`].
pub fn huber_selected_weighted(
    q: &[f32],
    outputs: usize,
    actions: &[u8],
    targets: &[f32],
    weights: &[f32],
    beta: f32,
    grad: &mut [f32],
) -> Result<f32, NnError> {
    selected(q, outputs, actions, targets, Some(weights), beta, grad)
}

fn selected(
    q: &[f32],
    outputs: usize,
    actions: &[u8],
    targets: &[f32],
    weights: Option<&[f32]>,
    beta: f32,
    grad: &mut [f32],
) -> Result<f32, NnError> {
    let n = actions.len();
    if n == 0 {
        return Err(NnError::EmptyBatch);
    }
    if !(beta >= 0.0 && beta.is_finite()) {
        return Err(NnError::InvalidHyperparameter(format!(
            "huber beta {beta} must be finite and >= 0"
        )));
    }
    if q.len() != outputs * n {
        return Err(NnError::BatchLength {
            what: "q-value matrix",
            expected: outputs * n,
            got: q.len(),
        });
    }
    if grad.len() != q.len() {
        return Err(NnError::BatchLength {
            what: "gradient buffer",
            expected: q.len(),
            got: grad.len(),
        });
    }
    if targets.len() != n {
        return Err(NnError::BatchLength {
            what: "targets",
            expected: n,
            got: targets.len(),
        });
    }
    if let Some(w) = weights.filter(|w| w.len() != n) {
        return Err(NnError::BatchLength {
            what: "importance weights",
            expected: n,
            got: w.len(),
        });
    }
    if let Some((row, &action)) = actions
        .iter()
        .enumerate()
        .find(|&(_, &a)| a as usize >= outputs)
    {
        return Err(NnError::ActionOutOfRange {
            action,
            row,
            outputs,
        });
    }
    grad.fill(0.0);
    let scale = 1.0 / n as f32;
    // f64 accumulation so the reported loss does not depend on batch order rounding.
    let mut total = 0.0f64;
    for (j, (&a, &y)) in actions.iter().zip(targets).enumerate() {
        let k = j * outputs + a as usize;
        let diff = q[k] - y;
        match weights {
            None => {
                total += f64::from(huber(diff, beta));
                grad[k] = huber_grad(diff, beta) * scale;
            }
            Some(w) => {
                total += f64::from(w[j] * huber(diff, beta));
                grad[k] = w[j] * huber_grad(diff, beta) * scale;
            }
        }
    }
    Ok((total / n as f64) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huber_matches_both_branches_and_is_continuous() {
        assert_eq!(huber(0.5, 1.0), 0.125);
        assert_eq!(huber(-2.0, 1.0), 1.5);
        assert!((huber(1.0 - 1e-6, 1.0) - huber(1.0, 1.0)).abs() < 1e-5);
        assert_eq!(huber(-3.0, 0.0), 3.0);
        assert_eq!(huber_grad(0.25, 1.0), 0.25);
        assert_eq!(huber_grad(-4.0, 1.0), -1.0);
        assert_eq!(huber_grad(4.0, 2.0), 1.0);
    }

    #[test]
    fn selected_loss_only_touches_chosen_actions() {
        // 3 outputs x 2 samples.
        let q = [1.0, 2.0, 3.0, -1.0, 0.0, 5.0];
        let mut g = [9.0; 6];
        let loss = huber_selected(&q, 3, &[1, 2], &[1.5, 1.0], 1.0, &mut g).unwrap();
        // Sample 0: diff 0.5 -> 0.125; sample 1: diff 4 -> 3.5.
        assert!((loss - (0.125 + 3.5) / 2.0).abs() < 1e-7);
        assert_eq!(g, [0.0, 0.25, 0.0, 0.0, 0.0, 0.5]);
    }

    #[test]
    fn weighted_loss_scales_each_sample() {
        let q = [1.0, 2.0, 3.0, -1.0, 0.0, 5.0];
        let (mut g, mut g1) = ([0.0; 6], [0.0; 6]);
        let loss = huber_selected_weighted(&q, 3, &[1, 2], &[1.5, 1.0], &[0.5, 0.25], 1.0, &mut g)
            .unwrap();
        assert!((loss - (0.5 * 0.125 + 0.25 * 3.5) / 2.0).abs() < 1e-7);
        assert_eq!(g, [0.0, 0.125, 0.0, 0.0, 0.0, 0.125]);
        let ones = huber_selected_weighted(&q, 3, &[1, 2], &[1.5, 1.0], &[1.0, 1.0], 1.0, &mut g1)
            .unwrap();
        let plain = huber_selected(&q, 3, &[1, 2], &[1.5, 1.0], 1.0, &mut g).unwrap();
        assert_eq!((ones.to_bits(), g1), (plain.to_bits(), g));
        assert!(matches!(
            huber_selected_weighted(&q, 3, &[1, 2], &[1.5, 1.0], &[1.0], 1.0, &mut g),
            Err(NnError::BatchLength { .. })
        ));
    }

    #[test]
    fn selected_loss_rejects_bad_input() {
        let q = [0.0; 6];
        let mut g = [0.0; 6];
        assert!(matches!(
            huber_selected(&q, 3, &[0, 3], &[0.0, 0.0], 1.0, &mut g),
            Err(NnError::ActionOutOfRange {
                action: 3,
                row: 1,
                outputs: 3
            })
        ));
        assert!(matches!(
            huber_selected(&q, 3, &[0], &[0.0], 1.0, &mut g),
            Err(NnError::BatchLength { .. })
        ));
        assert!(matches!(
            huber_selected(&q, 3, &[0, 1], &[0.0], 1.0, &mut g),
            Err(NnError::BatchLength { .. })
        ));
        assert_eq!(
            huber_selected(&[], 3, &[], &[], 1.0, &mut []),
            Err(NnError::EmptyBatch)
        );
    }
}
