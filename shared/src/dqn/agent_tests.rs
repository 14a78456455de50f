//! Tests of `dqn/agent.rs`.

use super::*;
use crate::dqn::ReplayBuffer;
use crate::nn::{DuelingHead, MlpWorkspace};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn one_hot(i: usize, n: usize) -> Vec<f32> {
    (0..n).map(|k| if k == i { 1.0 } else { 0.0 }).collect()
}

fn random_batch(r: &mut ChaCha8Rng, obs_dim: usize, n: usize, n_actions: usize) -> Batch {
    let mut b = Batch::new(obs_dim, n);
    for i in 0..n {
        let o: Vec<f32> = (0..obs_dim).map(|_| r.random_range(-1.0..1.0)).collect();
        let o2: Vec<f32> = (0..obs_dim).map(|_| r.random_range(-1.0..1.0)).collect();
        let a = r.random_range(0..n_actions) as u8;
        b.set(i, &o, a, r.random_range(-1.0..1.0), &o2, r.random_bool(0.1))
            .unwrap();
    }
    b
}

/// Deterministic chain 0-1-2-3-(4): action 1 moves right, action 0 moves
/// left (staying at 0); stepping right from 3 ends the episode with reward 1.
#[test]
fn learns_closed_form_q_values_of_a_chain() {
    const S: usize = 5;
    let gamma = 0.9f64;
    // Plain, Double, dueling, and prioritised (with priority updates) DQN.
    for (double_dqn, dueling, prioritized) in [
        (false, false, false),
        (true, false, false),
        (false, true, false),
        (true, true, true),
    ] {
        let config = DqnConfig {
            hidden_sizes: vec![32, 32],
            lr: 1e-3,
            gamma,
            batch_size: 32,
            target_update_every: 10,
            double_dqn,
            dueling,
            ..DqnConfig::default()
        };
        let mut r = rng(42);
        let mut agent = Agent::new(config, S, 2, &mut r).unwrap();
        let mut replay = if prioritized {
            let p = crate::dqn::Prioritization {
                alpha: 0.6,
                beta: 0.4,
                eps: 1e-3,
            };
            ReplayBuffer::prioritized(S, 100, p).unwrap()
        } else {
            ReplayBuffer::new(S, 100).unwrap()
        };
        for s in 0..4usize {
            let left = s.saturating_sub(1);
            replay
                .push(&one_hot(s, S), 0, 0.0, &one_hot(left, S), false)
                .unwrap();
            let done = s == 3;
            replay
                .push(
                    &one_hot(s, S),
                    1,
                    if done { 1.0 } else { 0.0 },
                    &one_hot(s + 1, S),
                    done,
                )
                .unwrap();
        }
        let mut batch = Batch::default();
        for _ in 0..4000 {
            replay.sample(&mut r, 32, &mut batch).unwrap();
            agent.learn(&batch).unwrap();
            replay
                .update_priorities(batch.slots(), agent.last_td_errors())
                .unwrap();
        }
        // Q*(s, right) = gamma^(3 - s); Q*(s, left) = gamma * V*(max(s - 1, 0)).
        let v = |s: usize| gamma.powi(3 - s as i32);
        let obs: Vec<f32> = (0..4).flat_map(|s| one_hot(s, S)).collect();
        let q = agent.q_values(&obs, 4).unwrap().clone_owned();
        for s in 0..4usize {
            let want = [gamma * v(s.saturating_sub(1)), v(s)];
            for a in 0..2 {
                let got = f64::from(q[(a, s)]);
                assert!(
                    (got - want[a]).abs() < 0.02,
                    "double={double_dqn} dueling={dueling} per={prioritized} Q({s},{a}) = {got}, want {}",
                    want[a]
                );
            }
        }
        let mut acts = [9u8; 4];
        agent.greedy_actions(&obs, 4, &mut acts).unwrap();
        assert_eq!(acts, [1, 1, 1, 1]);
        // The network actors fly computes the same Q-values.
        let plain = agent.policy_net().unwrap().into_owned();
        let mut ws = MlpWorkspace::new();
        let qp = plain.forward(&obs, 4, &mut ws).unwrap();
        assert_eq!(plain.sizes(), agent.config().layer_sizes(S, 2).as_slice());
        for (a, b) in qp.iter().zip(q.iter()) {
            assert!((a - b).abs() < 1e-5, "policy net {a} vs agent {b}");
        }
    }
}

#[test]
fn dueling_learn_steps_keep_the_cross_stream_weights_at_zero() {
    let config = DqnConfig {
        dueling: true,
        hidden_sizes: vec![8, 6],
        lr: 1e-2,
        ..DqnConfig::default()
    };
    let mut r = rng(12);
    let mut agent = Agent::new(config, 4, 3, &mut r).unwrap();
    assert_eq!(agent.online().sizes(), [4, 8, 12, 4]);
    assert_eq!(agent.n_actions(), 3);
    let batch = random_batch(&mut r, 4, 16, 3);
    let before = agent.online().params();
    for _ in 0..20 {
        agent.learn(&batch).unwrap();
    }
    let head = DuelingHead::for_net(agent.online()).unwrap();
    let mut masked = agent.online().clone();
    head.mask(&mut masked).unwrap();
    assert_eq!(
        &masked,
        agent.online(),
        "masked weights stayed exactly zero"
    );
    assert_ne!(agent.online().params(), before, "the rest learned");
}

#[test]
fn td_errors_and_importance_weights_enter_the_learn_step() {
    let mut r = rng(13);
    let mut agent = Agent::new(DqnConfig::default(), 4, 3, &mut r).unwrap();
    let batch = random_batch(&mut r, 4, 8, 3);
    // The actor-side estimate under the online network equals |y - Q(s, a)| with
    // plain max targets before any learning.
    let mut est = Vec::new();
    agent.estimate_td_errors(&batch, &mut est).unwrap();
    let y = agent.td_targets(&batch).unwrap().to_vec();
    let q = agent.q_values(batch.obs(), 8).unwrap().clone_owned();
    for j in 0..8 {
        let want = (y[j] - q[(usize::from(batch.actions()[j]), j)]).abs();
        assert!((est[j] - want).abs() < 1e-6, "{j}: {} vs {want}", est[j]);
    }
    let mut twin = agent.clone();
    let full = agent.learn(&batch).unwrap();
    assert_eq!(agent.last_td_errors(), est.as_slice());
    // Halving every importance weight halves the loss from the same state.
    let mut half = batch.clone();
    for j in 0..8 {
        half.set_weight(j, 0.5).unwrap();
    }
    let halved = twin.learn(&half).unwrap();
    assert!(full.loss > 0.0);
    assert!((halved.loss - 0.5 * full.loss).abs() < 1e-6 * full.loss.max(1.0));
    assert_eq!(halved.mean_q, full.mean_q);
    assert_ne!(twin.online().params(), agent.online().params());
}

#[test]
fn td_loss_falls_on_a_fixed_batch() {
    let config = DqnConfig {
        lr: 1e-3,
        target_update_every: u64::MAX,
        ..DqnConfig::default()
    };
    let mut r = rng(1);
    let mut agent = Agent::new(config, 35, 10, &mut r).unwrap();
    let batch = random_batch(&mut r, 35, 64, 10);
    let first = agent.learn(&batch).unwrap();
    let mut last = first;
    for _ in 0..300 {
        last = agent.learn(&batch).unwrap();
    }
    assert!(
        last.loss < 0.2 * first.loss,
        "loss {} -> {}",
        first.loss,
        last.loss
    );
    assert!(first.loss.is_finite() && first.mean_q.is_finite());
    assert_eq!(agent.learn_steps(), 301);
    assert_eq!(agent.adam().steps(), 301);
}

#[test]
fn double_dqn_target_differs_from_vanilla_in_a_crafted_case() {
    // Linear 1 -> 2 networks, s' = [1]: Q = W + b.
    let mut batch = Batch::new(1, 2);
    batch.set(0, &[1.0], 0, 0.5, &[1.0], false).unwrap();
    batch.set(1, &[1.0], 1, 2.0, &[1.0], true).unwrap();
    let mut targets = Vec::new();
    for double_dqn in [false, true] {
        let config = DqnConfig {
            hidden_sizes: vec![],
            gamma: 0.5,
            double_dqn,
            ..DqnConfig::default()
        };
        let mut agent = Agent::new(config, 1, 2, &mut rng(0)).unwrap();
        // Layout [W(2x1), b(2)]: online prefers action 0, target rates action 1 higher.
        agent.online.set_params(&[2.0, 1.0, 0.0, 0.0]).unwrap();
        agent.target.set_params(&[1.0, 3.0, 0.0, 0.0]).unwrap();
        targets.push(agent.td_targets(&batch).unwrap().to_vec());
    }
    // Vanilla: 0.5 + 0.5 * max(1, 3); double: 0.5 + 0.5 * Q_target(s', argmax online = 0).
    assert_eq!(targets[0], [2.0, 2.0]);
    assert_eq!(targets[1], [1.0, 2.0]);
}

#[test]
fn n_step_targets_discount_by_gamma_to_the_horizon() {
    let mut batch = Batch::new(1, 3);
    for (i, h) in [1u8, 3, 5].into_iter().enumerate() {
        batch.set(i, &[1.0], 0, 0.5, &[1.0], false).unwrap();
        batch.set_horizon(i, h).unwrap();
    }
    assert!(batch.set_horizon(0, 0).is_err());
    let config = DqnConfig {
        hidden_sizes: vec![],
        gamma: 0.5,
        ..DqnConfig::default()
    };
    let mut agent = Agent::new(config, 1, 2, &mut rng(0)).unwrap();
    // max_a Q_target(s') = 4 for every sample.
    agent.target.set_params(&[4.0, 1.0, 0.0, 0.0]).unwrap();
    let y = agent.td_targets(&batch).unwrap();
    assert_eq!(y, [0.5 + 0.5 * 4.0, 0.5 + 0.125 * 4.0, 0.5 + 0.03125 * 4.0]);
}

#[test]
fn terminal_transitions_do_not_bootstrap() {
    let mut r = rng(3);
    let mut agent = Agent::new(DqnConfig::default(), 4, 3, &mut r).unwrap();
    let mut batch = random_batch(&mut r, 4, 8, 3);
    for i in 0..8 {
        let (o, o2) = (
            batch.obs()[i * 4..i * 4 + 4].to_vec(),
            batch.next_obs()[i * 4..i * 4 + 4].to_vec(),
        );
        batch.set(i, &o, 0, i as f32, &o2, true).unwrap();
    }
    let y = agent.td_targets(&batch).unwrap();
    assert_eq!(y, (0..8).map(|i| i as f32).collect::<Vec<_>>());
}

#[test]
fn hard_target_update_copies_exactly_every_k_steps() {
    let config = DqnConfig {
        lr: 1e-3,
        target_update_every: 4,
        tau: 1.0,
        ..DqnConfig::default()
    };
    let mut r = rng(5);
    let mut agent = Agent::new(config, 6, 3, &mut r).unwrap();
    assert_eq!(agent.online, agent.target);
    let batch = random_batch(&mut r, 6, 16, 3);
    let initial = agent.target.params();
    for step in 1..=9 {
        agent.learn(&batch).unwrap();
        match step {
            1..=3 => assert_eq!(agent.target.params(), initial, "step {step}"),
            4 | 8 => assert_eq!(agent.target.params(), agent.online.params(), "step {step}"),
            _ => assert_ne!(agent.target.params(), agent.online.params(), "step {step}"),
        }
    }
}

#[test]
fn soft_target_update_blends() {
    let tau = 0.25f32;
    let config = DqnConfig {
        lr: 1e-2,
        target_update_every: 2,
        tau: f64::from(tau),
        ..DqnConfig::default()
    };
    let mut r = rng(6);
    let mut agent = Agent::new(config, 6, 3, &mut r).unwrap();
    let batch = random_batch(&mut r, 6, 16, 3);
    let before = agent.target.params();
    agent.learn(&batch).unwrap();
    assert_eq!(agent.target.params(), before);
    agent.learn(&batch).unwrap();
    let online = agent.online.params();
    let want: Vec<f32> = online
        .iter()
        .zip(&before)
        .map(|(&o, &t)| tau * o + (1.0 - tau) * t)
        .collect();
    assert_eq!(agent.target.params(), want);
    assert_ne!(agent.target.params(), online);
    assert_ne!(agent.target.params(), before);
}

#[test]
fn batched_greedy_actions_match_row_by_row() {
    let mut r = rng(8);
    let mut agent = Agent::new(DqnConfig::default(), 35, 10, &mut r).unwrap();
    let n = 17;
    // Wide inputs so the outputs are not dominated by the biases and actions vary.
    let obs: Vec<f32> = (0..35 * n).map(|_| r.random_range(-20.0..20.0)).collect();
    let mut batched = vec![0u8; n];
    agent.greedy_actions(&obs, n, &mut batched).unwrap();
    for j in 0..n {
        let mut one = [0u8];
        agent
            .greedy_actions(&obs[j * 35..(j + 1) * 35], 1, &mut one)
            .unwrap();
        assert_eq!(one[0], batched[j]);
        let q = agent.q_values(&obs[j * 35..(j + 1) * 35], 1).unwrap();
        assert_eq!(q.column(0).argmax().0, usize::from(one[0]));
    }
    assert!(
        batched.iter().any(|&a| a != batched[0]),
        "random network should not pick one action for all"
    );
    assert!(matches!(
        agent.greedy_actions(&obs, n, &mut [0; 3]),
        Err(DqnError::Length { .. })
    ));
    assert!(agent.greedy_actions(&obs[1..], n, &mut batched).is_err());
    agent.greedy_actions(&[], 0, &mut []).unwrap();
}

#[test]
fn epsilon_follows_the_schedule() {
    let agent = Agent::new(DqnConfig::default(), 5, 4, &mut rng(9)).unwrap();
    assert!((agent.epsilon(0) - 1.0).abs() < 1e-12);
}

#[test]
fn serde_round_trip_resumes_learning_bit_identically() {
    let config = DqnConfig {
        double_dqn: true,
        tau: 0.5,
        target_update_every: 3,
        ..DqnConfig::default()
    };
    let mut r = rng(10);
    let mut agent = Agent::new(config, 35, 10, &mut r).unwrap();
    let batch = random_batch(&mut r, 35, 64, 10);
    for _ in 0..5 {
        agent.learn(&batch).unwrap();
    }
    let cfg = bincode::config::standard();
    let bytes = bincode::serde::encode_to_vec(&agent, cfg).unwrap();
    let (mut back, _): (Agent, _) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
    assert_eq!(bincode::serde::encode_to_vec(&back, cfg).unwrap(), bytes);
    for _ in 0..4 {
        let (a, b) = (agent.learn(&batch).unwrap(), back.learn(&batch).unwrap());
        assert_eq!(a.loss.to_bits(), b.loss.to_bits());
    }
    let bits = |m: &Mlp| m.params().iter().map(|p| p.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&agent.online), bits(&back.online));
    assert_eq!(bits(&agent.target), bits(&back.target));
    assert_eq!(agent.adam, back.adam);
    assert_eq!(agent.learn_steps(), back.learn_steps());
}

#[test]
fn bad_batches_are_rejected_without_changing_state() {
    let mut r = rng(11);
    let mut agent = Agent::new(DqnConfig::default(), 4, 3, &mut r).unwrap();
    let before = agent.online.params();
    let mut batch = random_batch(&mut r, 4, 8, 3);
    let (o, o2) = (batch.obs()[..4].to_vec(), batch.next_obs()[..4].to_vec());
    batch.set(0, &o, 3, 0.0, &o2, false).unwrap();
    assert!(matches!(
        agent.learn(&batch),
        Err(DqnError::Nn(crate::nn::NnError::ActionOutOfRange {
            action: 3,
            row: 0,
            outputs: 3
        }))
    ));
    assert!(matches!(
        agent.learn(&random_batch(&mut r, 5, 8, 3)),
        Err(DqnError::Length { .. })
    ));
    assert!(agent.learn(&Batch::new(4, 0)).is_err());
    assert_eq!(agent.online.params(), before);
    assert_eq!((agent.learn_steps(), agent.adam().steps()), (0, 0));
    assert!(Agent::new(DqnConfig::default(), 4, 300, &mut r).is_err());
    assert!(
        Agent::new(
            DqnConfig {
                gamma: -1.0,
                ..DqnConfig::default()
            },
            4,
            3,
            &mut r
        )
        .is_err()
    );
}

#[test]
fn the_last_action_q_values_are_those_acted_on() {
    for dueling in [false, true] {
        let config = DqnConfig {
            dueling,
            ..DqnConfig::default()
        };
        let mut r = rng(14);
        let mut agent = Agent::new(config, 6, 4, &mut r).unwrap();
        let obs: Vec<f32> = (0..6 * 5).map(|_| r.random_range(-3.0..3.0)).collect();
        let mut acts = [0u8; 5];
        agent.greedy_actions(&obs, 5, &mut acts).unwrap();
        let seen = agent.last_action_q().to_vec();
        let q = agent.q_values(&obs, 5).unwrap().clone_owned();
        assert_eq!(seen.as_slice(), q.as_slice(), "dueling {dueling}");
        for (j, &a) in acts.iter().enumerate() {
            assert_eq!(usize::from(a), q.column(j).argmax().0);
        }
    }
}

/// Learn steps of one agent on fixed random batches; its parameters, losses and
/// last |TD errors| afterwards.
fn train_with_threads(config: &DqnConfig, threads: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut r = rng(77);
    let mut agent = Agent::new(config.clone(), 9, 4, &mut r).unwrap();
    agent.set_learner_threads(threads).unwrap();
    assert_eq!(agent.learner_threads(), threads);
    let mut losses = Vec::new();
    for _ in 0..25 {
        let batch = random_batch(&mut r, 9, config.batch_size, 4);
        losses.push(agent.learn(&batch).unwrap().loss);
    }
    (
        agent.online().params(),
        losses,
        agent.last_td_errors().to_vec(),
    )
}

#[test]
fn threaded_learning_is_deterministic_and_agrees_with_one_thread() {
    for (double_dqn, dueling) in [(false, false), (true, true)] {
        let config = DqnConfig {
            hidden_sizes: vec![24, 16],
            lr: 1e-3,
            batch_size: 37,
            target_update_every: 5,
            double_dqn,
            dueling,
            ..DqnConfig::default()
        };
        let (p1, l1, td1) = train_with_threads(&config, 1);
        for threads in [2, 3] {
            let (pa, la, tda) = train_with_threads(&config, threads);
            let (pb, lb, tdb) = train_with_threads(&config, threads);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&pa),
                bits(&pb),
                "{threads} threads are not deterministic"
            );
            assert_eq!(bits(&la), bits(&lb));
            assert_eq!(bits(&tda), bits(&tdb));
            assert_eq!(tda.len(), td1.len());
            // Other summation order, same maths: equal to rounding after 25 steps.
            let worst = pa
                .iter()
                .zip(&p1)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-4, "{threads} threads drift {worst} from one");
            assert!(pa != p1 || threads == 1 || la == l1);
            for (a, b) in la.iter().zip(&l1).chain(tda.iter().zip(&td1)) {
                assert!((a - b).abs() <= 1e-4 * (1.0 + b.abs()), "{a} vs {b}");
            }
        }
    }
}

#[test]
fn one_learner_thread_is_the_single_threaded_learner_and_zero_is_refused() {
    let config = DqnConfig {
        hidden_sizes: vec![16],
        batch_size: 8,
        ..DqnConfig::default()
    };
    let mut r = rng(5);
    let mut plain = Agent::new(config.clone(), 9, 4, &mut r).unwrap();
    let mut one = plain.clone();
    one.set_learner_threads(3).unwrap();
    one.set_learner_threads(1).unwrap();
    assert!(matches!(
        one.set_learner_threads(0),
        Err(DqnError::Config(_))
    ));
    assert_eq!(one.learner_threads(), 1);
    for _ in 0..5 {
        let batch = random_batch(&mut r, 9, 8, 4);
        plain.learn(&batch).unwrap();
        one.learn(&batch).unwrap();
    }
    let bits = |a: &Agent| {
        a.online()
            .params()
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&plain), bits(&one));
}
