//! Tests of `dqn/replay.rs`.

use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn filled(cap: usize, count: usize) -> ReplayBuffer {
    let mut b = ReplayBuffer::new(3, cap).unwrap();
    for k in 0..count {
        let v = k as f32;
        b.push(
            &[v, v + 0.5, -v],
            (k % 10) as u8,
            v * 0.1,
            &[v + 1.0, 0.0, 1.0],
            k % 4 == 3,
        )
        .unwrap();
    }
    b
}

#[test]
fn ring_overwrites_oldest() {
    let b = filled(4, 6);
    assert_eq!((b.len(), b.capacity(), b.total_pushed()), (4, 4, 6));
    // Transitions 0 and 1 are gone; the oldest kept is 2.
    let firsts: Vec<f32> = (0..4).map(|i| b.get(i).unwrap().obs[0]).collect();
    assert_eq!(firsts, [2.0, 3.0, 4.0, 5.0]);
    let t = b.get(1).unwrap();
    assert_eq!(
        (t.action, t.reward, t.done, t.next_obs),
        (3, 0.3f32 * 1.0, true, &[4.0f32, 0.0, 1.0][..])
    );
    assert!(b.get(4).is_none());
    let partial = filled(4, 2);
    assert_eq!(partial.len(), 2);
    assert_eq!(partial.get(0).unwrap().obs[0], 0.0);
}

#[test]
fn sampling_is_deterministic_for_a_seed_and_draws_stored_transitions() {
    let b = filled(50, 80);
    let (mut x, mut y) = (Batch::default(), Batch::new(3, 16));
    b.sample(&mut ChaCha8Rng::seed_from_u64(9), 16, &mut x)
        .unwrap();
    b.sample(&mut ChaCha8Rng::seed_from_u64(9), 16, &mut y)
        .unwrap();
    assert_eq!(x, y);
    let mut z = Batch::default();
    b.sample(&mut ChaCha8Rng::seed_from_u64(10), 16, &mut z)
        .unwrap();
    assert_ne!(x, z);
    for j in 0..16 {
        let k = x.obs()[j * 3];
        assert!(
            (30.0..80.0).contains(&k),
            "sampled an overwritten transition {k}"
        );
        let k = k as usize;
        assert_eq!(x.actions()[j], (k % 10) as u8);
        assert_eq!(x.rewards()[j], k as f32 * 0.1);
        assert_eq!(x.next_obs()[j * 3], k as f32 + 1.0);
        assert_eq!(x.dones()[j], if k % 4 == 3 { 1.0 } else { 0.0 });
    }
}

#[test]
fn serde_round_trip_is_exact() {
    let b = filled(8, 13);
    let mut back = round_trip(&b);
    // The restored ring keeps overwriting in the same order.
    let mut b = b;
    b.push(&[9.0; 3], 1, 1.0, &[9.0; 3], false).unwrap();
    back.push(&[9.0; 3], 1, 1.0, &[9.0; 3], false).unwrap();
    assert_eq!(back, b);
    round_trip(&b);
}

/// Encodes and decodes `b`, checks the copy is equal and samples the same batch.
fn round_trip(b: &ReplayBuffer) -> ReplayBuffer {
    let cfg = bincode::config::standard();
    let bytes = bincode::serde::encode_to_vec(b, cfg).unwrap();
    let (back, _): (ReplayBuffer, _) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
    assert_eq!(&back, b);
    let (mut s1, mut s2) = (Batch::default(), Batch::default());
    b.sample(&mut ChaCha8Rng::seed_from_u64(1), 5, &mut s1)
        .unwrap();
    back.sample(&mut ChaCha8Rng::seed_from_u64(1), 5, &mut s2)
        .unwrap();
    assert_eq!(s1, s2);
    back
}

#[test]
fn corrupt_serialised_buffer_is_rejected() {
    let mut b = filled(8, 3);
    b.next = 5;
    let cfg = bincode::config::standard();
    let bytes = bincode::serde::encode_to_vec(&b, cfg).unwrap();
    assert!(bincode::serde::decode_from_slice::<ReplayBuffer, _>(&bytes, cfg).is_err());
}

#[test]
fn bad_pushes_and_empty_sampling_are_errors() {
    let mut b = ReplayBuffer::new(3, 4).unwrap();
    let mut out = Batch::default();
    assert_eq!(
        b.sample(&mut ChaCha8Rng::seed_from_u64(0), 4, &mut out),
        Err(DqnError::EmptyReplay)
    );
    assert!(matches!(
        b.push(&[0.0; 2], 0, 0.0, &[0.0; 3], false),
        Err(DqnError::Length { .. })
    ));
    assert!(matches!(
        b.push(&[0.0; 3], 0, f32::NAN, &[0.0; 3], false),
        Err(DqnError::NonFinite { .. })
    ));
    assert!(matches!(
        b.push(&[0.0; 3], 0, 0.0, &[f32::INFINITY, 0.0, 0.0], false),
        Err(DqnError::NonFinite { .. })
    ));
    assert!(b.is_empty());
    assert!(ReplayBuffer::new(0, 4).is_err());
    assert!(ReplayBuffer::new(3, 0).is_err());
    let mut batch = Batch::new(3, 2);
    assert_eq!(
        batch.set(2, &[0.0; 3], 0, 0.0, &[0.0; 3], false),
        Err(DqnError::IndexOutOfRange { index: 2, len: 2 })
    );
    assert!(batch.set(1, &[0.0; 4], 0, 0.0, &[0.0; 3], false).is_err());
}

#[test]
fn memory_per_transition_counts_both_observations() {
    let b = ReplayBuffer::new(35, 10).unwrap();
    assert_eq!(b.bytes_per_transition(), 2 * 35 * 4 + 1 + 1 + 4 + 1);
}

fn prioritized(cap: usize) -> ReplayBuffer {
    let p = Prioritization {
        alpha: 1.0,
        beta: 1.0,
        eps: 1e-3,
    };
    ReplayBuffer::prioritized(3, cap, p).unwrap()
}

#[test]
fn prioritized_sampling_follows_td_errors_and_updates() {
    let mut b = prioritized(4);
    let t = |v: f32| Transition {
        obs: &[0.0; 3],
        action: v as u8,
        reward: v,
        next_obs: &[0.0; 3],
        done: false,
        horizon: 2,
    };
    // An actor's estimate sets the priority; none gives the largest so far.
    b.push_transition(&t(0.0), Some(1.0)).unwrap();
    b.push_transition(&t(1.0), Some(3.0)).unwrap();
    b.push_transition(&t(2.0), None).unwrap();
    assert!((b.priority(0).unwrap() - 1.001).abs() < 1e-12);
    assert_eq!(b.priority(2), b.priority(1));
    let mut r = ChaCha8Rng::seed_from_u64(4);
    let mut batch = Batch::default();
    let mut count = [0usize; 3];
    for _ in 0..2000 {
        b.sample(&mut r, 7, &mut batch).unwrap();
        for (j, &s) in batch.slots().iter().enumerate() {
            count[s] += 1;
            assert_eq!(batch.actions()[j], s as u8);
            assert_eq!(batch.horizons()[j], 2);
        }
    }
    // Priorities 1 : 3 : 3 of 7.
    let share = |k: usize| count[k] as f64 / 14_000.0;
    assert!((share(0) - 1.0 / 7.0).abs() < 0.02, "{count:?}");
    assert!((share(1) - 3.0 / 7.0).abs() < 0.02, "{count:?}");
    // Rare samples weigh more: with beta 1, weights are p_min / p_i in the batch.
    while !batch.slots().contains(&0) || !batch.slots().contains(&1) {
        b.sample(&mut r, 7, &mut batch).unwrap();
    }
    for (&s, &w) in batch.slots().iter().zip(batch.weights()) {
        let want = if s == 0 { 1.0 } else { 1.001 / 3.001 };
        assert!((f64::from(w) - want).abs() < 1e-6, "slot {s} weight {w}");
    }
    b.update_priorities(&[0, 1], &[9.0, 0.0]).unwrap();
    assert!((b.priority(0).unwrap() - 9.001).abs() < 1e-9);
    assert!((b.priority(1).unwrap() - 0.001).abs() < 1e-12);
    assert!(b.update_priorities(&[3], &[1.0]).is_err(), "empty slot");
    assert!(b.update_priorities(&[0], &[f32::NAN]).is_err());
    // A uniform buffer reports no priorities and ignores updates.
    let mut u = filled(4, 4);
    assert_eq!(u.priority(0), None);
    u.update_priorities(&[0], &[1.0]).unwrap();
}

#[test]
fn prioritized_buffers_round_trip_and_refuse_a_mismatched_tree() {
    let mut b = prioritized(5);
    for k in 0..7 {
        let v = k as f32;
        b.push_transition(
            &Transition {
                obs: &[v; 3],
                action: 1,
                reward: v,
                next_obs: &[v; 3],
                done: k == 3,
                horizon: 1 + (k % 3) as u8,
            },
            Some(v),
        )
        .unwrap();
    }
    round_trip(&b);
    let cfg = bincode::config::standard();
    let mut partial = prioritized(5);
    partial
        .push_transition(&b.get(0).unwrap(), Some(1.0))
        .unwrap();
    let mut bad = partial.clone();
    bad.priorities.as_mut().unwrap().tree = SumTree::new(4).unwrap();
    let bytes = bincode::serde::encode_to_vec(&bad, cfg).unwrap();
    assert!(bincode::serde::decode_from_slice::<ReplayBuffer, _>(&bytes, cfg).is_err());
    let mut bad = partial;
    bad.priorities.as_mut().unwrap().tree.set(3, 1.0).unwrap();
    let bytes = bincode::serde::encode_to_vec(&bad, cfg).unwrap();
    assert!(
        bincode::serde::decode_from_slice::<ReplayBuffer, _>(&bytes, cfg).is_err(),
        "a priority on an empty slot"
    );
    let bad = Prioritization {
        alpha: 0.6,
        beta: 2.0,
        eps: 1e-3,
    };
    assert!(ReplayBuffer::prioritized(3, 4, bad).is_err());
}
