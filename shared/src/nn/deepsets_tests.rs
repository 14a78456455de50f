//! Deep Sets on an Mlp: invariance to the order of the rows, at init and after learning
//! (alone, with dueling, over two learner threads), and errors that name the shapes.

use super::*;
use crate::dqn::config::Encoder;
use crate::dqn::{Agent, Batch, DqnConfig};
use crate::nn::MlpWorkspace;
use crate::obs::knn::{KNN_OWN_FEATURES, KNN_ROW_FEATURES, knn_dim};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// `n` random observations of `k` rows of `row` then `own` floats, and the same with the
/// rows of each observation in another order (rotated by one, first two swapped).
fn permuted_inputs(
    r: &mut ChaCha8Rng,
    k: usize,
    row: usize,
    own: usize,
    n: usize,
) -> (Vec<f32>, Vec<f32>) {
    let dim = k * row + own;
    let x: Vec<f32> = (0..dim * n).map(|_| r.random_range(-1.0..1.0)).collect();
    let mut y = x.clone();
    for (xo, yo) in x.chunks_exact(dim).zip(y.chunks_exact_mut(dim)) {
        let mut order: Vec<usize> = (1..k).chain([0]).collect();
        order.swap(0, 1);
        for (dst, &src) in order.iter().enumerate() {
            yo[dst * row..(dst + 1) * row].copy_from_slice(&xo[src * row..(src + 1) * row]);
        }
    }
    assert_ne!(x, y);
    (x, y)
}

fn assert_close(a: &[f32], b: &[f32], what: &str) {
    for (i, (p, q)) in a.iter().zip(b).enumerate() {
        assert!(
            (p - q).abs() <= 1e-5 * (1.0 + p.abs()),
            "{what} [{i}]: {p} vs {q}"
        );
    }
}

#[test]
fn output_is_invariant_to_the_order_of_rows_at_init() {
    let mut r = ChaCha8Rng::seed_from_u64(3);
    let d = DeepSets::new(5, 3, 2, &[6, 4]).unwrap();
    let sizes = [17, 36, 24, 7, 3];
    assert_eq!(d.encoder_layer_sizes(), [36, 24]);
    let mut net = Mlp::new(&sizes, &mut r).unwrap();
    assert!(!d.holds(&net).unwrap(), "a plain init is not tied");
    d.init(&mut net, &mut r).unwrap();
    assert!(d.holds(&net).unwrap());
    let (x, y) = permuted_inputs(&mut r, 5, 3, 2, 9);
    let (mut wa, mut wb) = (MlpWorkspace::new(), MlpWorkspace::new());
    let a = net
        .forward(&x, 9, &mut wa)
        .unwrap()
        .iter()
        .copied()
        .collect::<Vec<_>>();
    let b = net
        .forward(&y, 9, &mut wb)
        .unwrap()
        .iter()
        .copied()
        .collect::<Vec<_>>();
    assert_close(&a, &b, "outputs");
    // The ownship block does matter: changing it changes the output.
    let mut z = x.clone();
    z[15] += 1.0;
    let c = net
        .forward(&z, 9, &mut wb)
        .unwrap()
        .iter()
        .copied()
        .collect::<Vec<_>>();
    assert!(
        a[..3]
            .iter()
            .zip(&c[..3])
            .any(|(p, q)| (p - q).abs() > 1e-4)
    );
}

#[test]
fn tied_gradients_are_the_sum_and_off_block_ones_vanish() {
    let mut r = ChaCha8Rng::seed_from_u64(4);
    let d = DeepSets::new(3, 2, 2, &[2]).unwrap();
    let net = Mlp::new(&[8, 8, 3, 2], &mut r).unwrap();
    let g0: Vec<f32> = (0..net.num_params()).map(|i| i as f32).collect();
    let mut g = g0.clone();
    d.tie_grads(&net, &mut g).unwrap();
    // Layer 0 is 8 x 8 column-major: W[r, c] at c * 8 + r. Intruder block b: rows 2b..2b+2,
    // columns 2b..2b+2; W[0, 0] is tied with W[2, 2] and W[4, 4].
    let want = g0[0] + g0[2 * 8 + 2] + g0[4 * 8 + 4];
    assert_eq!((g[0], g[2 * 8 + 2], g[4 * 8 + 4]), (want, want, want));
    assert_eq!(g[8 + 2], 0.0, "W[2, 1] reads block 0 into block 1");
    assert_eq!(g[7 * 8], 0.0, "W[0, 7] reads the ownship into block 0");
    let own = 7 * 8 + 7;
    assert_eq!(g[own], g0[own], "ownship block untied");
    assert!(matches!(
        d.tie_grads(&net, &mut g[1..]),
        Err(NnError::ParamLength { .. })
    ));
}

fn knn_config(dueling: bool) -> DqnConfig {
    DqnConfig {
        encoder: Encoder::DeepSets,
        encoder_sizes: vec![8],
        hidden_sizes: vec![16, 16],
        dueling,
        lr: 1e-3,
        ..DqnConfig::default()
    }
}

fn random_batch(r: &mut ChaCha8Rng, obs_dim: usize, n: usize) -> Batch {
    let mut b = Batch::new(obs_dim, n);
    for i in 0..n {
        let o: Vec<f32> = (0..obs_dim).map(|_| r.random_range(-1.0..1.0)).collect();
        let o2: Vec<f32> = (0..obs_dim).map(|_| r.random_range(-1.0..1.0)).collect();
        b.set(
            i,
            &o,
            r.random_range(0..10),
            r.random_range(-1.0..1.0),
            &o2,
            r.random_bool(0.1),
        )
        .unwrap();
    }
    b
}

#[test]
fn rows_stay_interchangeable_after_100_learn_steps() {
    let k = 8;
    let dim = knn_dim(k);
    for (dueling, threads) in [(false, 1), (true, 1), (false, 2)] {
        let mut r = ChaCha8Rng::seed_from_u64(5);
        let cfg = knn_config(dueling);
        let mut agent = Agent::new(cfg.clone(), dim, 10, &mut r).unwrap();
        agent.set_learner_threads(threads).unwrap();
        assert_eq!(agent.online().sizes()[1], (k + 1) * 8);
        let sets = cfg.deepsets(dim).unwrap().unwrap();
        let before = agent.online().params();
        for _ in 0..100 {
            let b = random_batch(&mut r, dim, 32);
            agent.learn(&b).unwrap();
        }
        assert_ne!(agent.online().params(), before, "it learned");
        assert!(
            sets.holds(agent.online()).unwrap(),
            "online tied ({dueling}, {threads})"
        );
        assert!(sets.holds(agent.target()).unwrap(), "target tied");
        let policy = agent.policy_net().unwrap().into_owned();
        assert!(sets.holds(&policy).unwrap(), "the acting net too");
        let (x, y) = permuted_inputs(&mut r, k, KNN_ROW_FEATURES, KNN_OWN_FEATURES, 7);
        let qa: Vec<f32> = agent.q_values(&x, 7).unwrap().iter().copied().collect();
        let qb: Vec<f32> = agent.q_values(&y, 7).unwrap().iter().copied().collect();
        assert_close(&qa, &qb, "Q-values");
        // A checkpoint round trip keeps the structure and the hook.
        let bytes = bincode::serde::encode_to_vec(&agent, bincode::config::standard()).unwrap();
        let (mut back, _): (Agent, _) =
            bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).unwrap();
        back.learn(&random_batch(&mut r, dim, 32)).unwrap();
        assert!(sets.holds(back.online()).unwrap(), "tied after resuming");
    }
}

#[test]
fn shapes_are_named_in_errors() {
    let e = DeepSets::new(0, 3, 2, &[4]).unwrap_err().to_string();
    assert!(e.contains("k 0") && e.contains("encoder_sizes [4]"), "{e}");
    let d = DeepSets::new(4, 3, 2, &[4]).unwrap();
    let net = Mlp::zeros(&[14, 16, 10]).unwrap();
    let e = d.holds(&net).unwrap_err().to_string();
    assert!(
        e.contains("[14, 16, 10]") && e.contains("input 14") && e.contains("[20]"),
        "{e}"
    );
    // The configuration refuses deepsets on a sector layout, naming the field and the fix.
    let mut r = ChaCha8Rng::seed_from_u64(6);
    let e = Agent::new(knn_config(false), 35, 10, &mut r)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("dqn.encoder") && e.contains("knn8") && e.contains("35"),
        "{e}"
    );
    let bad = DqnConfig {
        encoder_sizes: vec![],
        ..knn_config(false)
    };
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("dqn.encoder_sizes"), "{e}");
    // The default stays the plain network, shapes unchanged.
    let plain = DqnConfig::default();
    assert_eq!(plain.encoder, Encoder::Mlp);
    assert_eq!(plain.layer_sizes(knn_dim(8), 10), [99, 64, 64, 64, 10]);
    assert_eq!(
        knn_config(false).layer_sizes(knn_dim(8), 10),
        [99, 72, 16, 16, 10]
    );
    assert_eq!(
        knn_config(true).layer_sizes(knn_dim(16), 10),
        [187, 136, 16, 32, 10]
    );
}
