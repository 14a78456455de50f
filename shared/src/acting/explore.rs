//! Choosing actions from Q-values: the greedy action, and the one epsilon-greedy
//! exploration every training actor uses (inline or as a process).

use rand::Rng;

use crate::policy::NUM_ACTIONS;

/// Index of the largest of one observation's `NUM_ACTIONS` Q-values, the first on ties.
pub fn greedy(q: &[f32]) -> u8 {
    let mut best = 0;
    for (action, &value) in q.iter().enumerate().skip(1) {
        if value > q[best] {
            best = action;
        }
    }
    // NUM_ACTIONS (10) fits a u8.
    best as u8
}

/// Epsilon-greedy over Q-values (`NUM_ACTIONS` per observation, back to back): each
/// observation independently takes a uniformly random action with probability
/// `epsilon`, else its greedy one. Draws one uniform `f64` per observation, plus one
/// action draw per explored observation, in order: training's reproducibility (and
/// the shipped model's bytes) rest on this order.
pub fn epsilon_greedy<R: Rng + ?Sized>(q: &[f32], epsilon: f64, rng: &mut R, out: &mut [u8]) {
    debug_assert_eq!(
        q.len(),
        out.len() * NUM_ACTIONS,
        "one Q-row per action slot"
    );
    for (action, row) in out.iter_mut().zip(q.chunks_exact(NUM_ACTIONS)) {
        *action = greedy(row);
    }
    for action in out.iter_mut() {
        if rng.random::<f64>() < epsilon {
            *action = rng.random_range(0..NUM_ACTIONS) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn rows(n: usize) -> Vec<f32> {
        // Row k's best action is k % NUM_ACTIONS.
        (0..n * NUM_ACTIONS)
            .map(|j| {
                let (row, action) = (j / NUM_ACTIONS, j % NUM_ACTIONS);
                if action == row % NUM_ACTIONS {
                    1.0
                } else {
                    -(action as f32)
                }
            })
            .collect()
    }

    #[test]
    fn greedy_takes_the_first_of_equal_maxima() {
        assert_eq!(
            greedy(&[0.0, 3.0, -1.0, 3.0, 2.0, 0.5, 0.0, 0.0, -2.0, 1.0]),
            1
        );
        assert_eq!(greedy(&[7.0; NUM_ACTIONS]), 0);
    }

    #[test]
    fn epsilon_zero_is_greedy_and_one_is_uniform() {
        let n = 20_000;
        let q = rows(n);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut out = vec![0u8; n];
        epsilon_greedy(&q, 0.0, &mut rng, &mut out);
        assert!(
            out.iter()
                .enumerate()
                .all(|(k, &a)| usize::from(a) == k % NUM_ACTIONS)
        );
        epsilon_greedy(&q, 1.0, &mut rng, &mut out);
        let mut counts = [0usize; NUM_ACTIONS];
        for &a in &out {
            counts[usize::from(a)] += 1;
        }
        let expected = n as f64 / NUM_ACTIONS as f64;
        // Chi-square with 9 degrees of freedom: 27.9 is its 0.999 quantile.
        let chi2: f64 = counts
            .iter()
            .map(|&c| (c as f64 - expected).powi(2) / expected)
            .sum();
        assert!(chi2 < 27.9, "uniform exploration: {counts:?}");
    }

    #[test]
    fn the_explored_share_is_epsilon() {
        let n = 40_000;
        let q = rows(n);
        let mut out = vec![0u8; n];
        let epsilon = 0.3;
        epsilon_greedy(&q, epsilon, &mut ChaCha8Rng::seed_from_u64(2), &mut out);
        let off_greedy = out
            .iter()
            .enumerate()
            .filter(|&(k, &a)| usize::from(a) != k % NUM_ACTIONS)
            .count();
        // An explored draw hits the greedy action 1 time in NUM_ACTIONS.
        let want = epsilon * (1.0 - 1.0 / NUM_ACTIONS as f64);
        let got = off_greedy as f64 / n as f64;
        let sd = (want * (1.0 - want) / n as f64).sqrt();
        assert!((got - want).abs() < 5.0 * sd, "{got} vs {want}");
    }

    #[test]
    fn the_same_seed_explores_the_same_way() {
        let q = rows(500);
        let (mut a, mut b) = (vec![0u8; 500], vec![0u8; 500]);
        epsilon_greedy(&q, 0.5, &mut ChaCha8Rng::seed_from_u64(3), &mut a);
        epsilon_greedy(&q, 0.5, &mut ChaCha8Rng::seed_from_u64(3), &mut b);
        assert_eq!(a, b);
    }
}
