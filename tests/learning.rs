//! Learning on the simulator itself: the TD loss on simulator transitions falls.

use airsep::dqn::Batch;
use airsep::rollout::{Returns, Rollout};
use airsep::run_config::RunConfig;
use airsep::training::Learner;
use rand::SeedableRng;

#[test]
fn td_loss_falls_on_simulator_transitions() {
    let mut cfg = RunConfig {
        seed: 4,
        ..RunConfig::default()
    };
    cfg.dqn.replay_capacity = 5000;
    let mut learner = Learner::new(cfg.clone()).unwrap();
    // Fill replay with transitions of a mixed policy flown in the real simulator.
    let mut r = Rollout::new(cfg.sim.clone(), Returns::ONE_STEP, cfg.seed, 0, 0).unwrap();
    let mut k = 0u8;
    let mut trans = Vec::new();
    while trans.len() < 4000 {
        r.step(
            |_, acts| {
                for a in acts.iter_mut() {
                    k = k.wrapping_mul(17).wrapping_add(5);
                    *a = if k.is_multiple_of(4) { k % 10 } else { 0 };
                }
            },
            |step| {
                let t = step.transition;
                trans.push((
                    t.obs.to_vec(),
                    t.action,
                    t.reward,
                    t.next_obs.to_vec(),
                    t.done,
                ))
            },
        )
        .unwrap();
    }
    for (o, a, rw, n, d) in &trans {
        learner.state.replay.push(o, *a, *rw, n, *d).unwrap();
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut batch = Batch::default();
    learner
        .state
        .replay
        .sample(&mut rng, 512, &mut batch)
        .unwrap();
    let first = learner.state.agent.learn(&batch).unwrap().loss;
    let mut last = first;
    for _ in 0..300 {
        last = learner.state.agent.learn(&batch).unwrap().loss;
    }
    assert!(first.is_finite() && last.is_finite());
    assert!(last < 0.5 * first, "TD loss {first} -> {last}");
}
