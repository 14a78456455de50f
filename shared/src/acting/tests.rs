use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::config::SimConfig;
use crate::dqn::td_errors;
use crate::nn::{Mlp, MlpWorkspace};

/// Q-values that rank `favourite` first for every observation; counts its calls.
struct FixedNet {
    favourite: u8,
    q: Vec<f32>,
    forward_calls: usize,
    rows_seen: usize,
}

impl FixedNet {
    fn new(favourite: u8) -> Self {
        Self {
            favourite,
            q: Vec::new(),
            forward_calls: 0,
            rows_seen: 0,
        }
    }
}

impl QNetwork for FixedNet {
    fn q_values(&mut self, _obs: &[f32], n: usize) -> Result<&[f32], DqnError> {
        self.forward_calls += 1;
        self.rows_seen += n;
        self.q.clear();
        for _ in 0..n {
            self.q.extend((0..NUM_ACTIONS).map(|a| {
                if a == usize::from(self.favourite) {
                    1.0
                } else {
                    -(a as f32)
                }
            }));
        }
        Ok(&self.q)
    }

    fn td_errors(&mut self, batch: &Batch, out: &mut Vec<f32>) -> Result<(), DqnError> {
        out.clear();
        out.extend(batch.rewards().iter().map(|r| r.abs() + 1.0));
        Ok(())
    }
}

/// Everything a sink receives, owned.
#[derive(Default)]
struct Recorder {
    actions: Vec<u8>,
    rewards: Vec<f32>,
    horizons: Vec<u8>,
    priorities: Vec<Option<f32>>,
    episodes: Vec<(usize, u64, EpisodeMetrics)>,
}

impl TransitionSink for Recorder {
    type Error = crate::training::TrainError;

    fn transition(
        &mut self,
        transition: &Transition<'_>,
        priority: Option<f32>,
    ) -> Result<(), Self::Error> {
        self.actions.push(transition.action);
        self.rewards.push(transition.reward);
        self.horizons.push(transition.horizon);
        self.priorities.push(priority);
        Ok(())
    }

    fn episode_end(&mut self, end: &EpisodeEnd<'_>) -> Result<(), Self::Error> {
        self.episodes.push((end.env, end.env_steps, *end.metrics));
        Ok(())
    }
}

fn actor(envs: usize, n_step: usize, shield: bool, prioritized: bool) -> Actor {
    let mut config = RunConfig {
        seed: 4,
        ..RunConfig::default()
    };
    config.dqn.n_step = n_step;
    config.train.exit_shield = shield;
    config.dqn.prioritized = prioritized;
    Actor::for_run(&config, 2, envs, 0).unwrap()
}

fn explore(epsilon: f64) -> Behaviour {
    Behaviour::Explore { epsilon }
}

#[test]
fn one_forward_pass_per_step_covers_every_simulator() {
    let mut actor = actor(3, 1, false, false);
    let mut net = FixedNet::new(0);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut sink = Recorder::default();
    let active: usize = actor
        .rollouts()
        .iter()
        .map(|r| r.env().flights().iter().filter(|f| f.is_active()).count())
        .sum();
    let summary = actor
        .step(&mut net, explore(0.0), &mut rng, &mut sink)
        .unwrap();
    assert_eq!(net.forward_calls, 1);
    assert_eq!(net.rows_seen, active);
    assert_eq!(
        summary.transitions, active,
        "one transition per acting flight"
    );
    assert_eq!(sink.actions.len(), active);
    assert_eq!(actor.env_steps(), 3);
    // The simulators fly different scenarios.
    let first = actor.rollouts()[0].env().obs_all();
    assert!(
        actor.rollouts()[1..]
            .iter()
            .all(|r| r.env().obs_all() != first)
    );
}

#[test]
fn exploration_is_greedy_at_zero_and_takes_the_epsilon_share() {
    let greedy_action = 8;
    let share_off_greedy = |epsilon: f64| {
        let mut actor = actor(2, 1, false, false);
        let mut net = FixedNet::new(greedy_action);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut sink = Recorder::default();
        for _ in 0..150 {
            actor
                .step(&mut net, explore(epsilon), &mut rng, &mut sink)
                .unwrap();
        }
        let off = sink.actions.iter().filter(|&&a| a != greedy_action).count();
        (off as f64 / sink.actions.len() as f64, sink.actions.len())
    };
    assert_eq!(share_off_greedy(0.0).0, 0.0);
    let epsilon = 0.4;
    let (got, n) = share_off_greedy(epsilon);
    // An explored draw lands on the greedy action 1 time in NUM_ACTIONS.
    let want = epsilon * (1.0 - 1.0 / NUM_ACTIONS as f64);
    let sd = (want * (1.0 - want) / n as f64).sqrt();
    assert!((got - want).abs() < 5.0 * sd, "{got} vs {want} over {n}");
}

#[test]
fn the_same_seed_flies_the_same_way_and_rules_of_the_air_draw_nothing() {
    let fly = |behaviour: Behaviour| {
        let mut actor = actor(2, 1, false, false);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut sink = Recorder::default();
        for _ in 0..40 {
            actor
                .step(&mut FixedNet::new(0), behaviour, &mut rng, &mut sink)
                .unwrap();
        }
        (sink.actions, rand::Rng::random::<u64>(&mut rng))
    };
    assert_eq!(fly(explore(0.5)), fly(explore(0.5)));
    let untouched = rand::Rng::random::<u64>(&mut ChaCha8Rng::seed_from_u64(3));
    let (roa_actions, next_draw) = fly(Behaviour::RulesOfTheAir);
    assert_eq!(next_draw, untouched, "the warm-up draws no random number");
    assert!(
        roa_actions.contains(&0),
        "roa keeps course most of the time"
    );
}

#[test]
fn exploring_behind_the_shield_loses_no_flight_to_the_boundary() {
    let exits = |shield: bool| {
        let mut actor = actor(2, 1, shield, false);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut sink = Recorder::default();
        // Uniform exploration: unshielded, flights leave the sector.
        while sink.episodes.len() < 4 {
            actor
                .step(&mut FixedNet::new(1), explore(1.0), &mut rng, &mut sink)
                .unwrap();
        }
        sink.episodes.iter().map(|e| e.2.exited).sum::<u32>()
    };
    assert!(exits(false) > 0);
    assert_eq!(exits(true), 0);
}

#[test]
fn priorities_are_the_acting_networks_td_errors() {
    let mut actor = actor(2, 3, false, true);
    let config = RunConfig::default();
    let mlp = Mlp::new(&config.layer_sizes(), &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
    let gamma = config.dqn.gamma as f32;
    let mut net = PolicyNet::new(mlp.clone(), config.obs_layout().dim(), gamma).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut sink = Recorder::default();
    // Enough steps for 3-step transitions and a finished episode's short ones.
    while sink.episodes.is_empty() {
        actor
            .step(&mut net, explore(0.3), &mut rng, &mut sink)
            .unwrap();
    }
    assert!(sink.priorities.iter().all(|p| p.is_some_and(|p| p >= 0.0)));
    // The last step's transitions, recomputed one by one, give the same priorities.
    let last = actor.pending.len();
    assert!(last > 0);
    let (mut ws, mut buf, mut one) = (MlpWorkspace::new(), Vec::new(), Vec::new());
    for k in 0..last {
        let mut single = Batch::default();
        single.clear(config.obs_layout().dim());
        single.push(&actor.pending.get(k).unwrap()).unwrap();
        td_errors(&mlp, None, gamma, &single, &mut ws, &mut buf, &mut one).unwrap();
        let sent = sink.priorities[sink.priorities.len() - last + k].unwrap();
        assert!(
            (sent - one[0]).abs() <= 1e-5 * one[0].max(1.0),
            "{sent} vs {}",
            one[0]
        );
    }
    // Without prioritised replay no priority is estimated.
    let mut plain = self::actor(1, 1, false, false);
    let mut sink = Recorder::default();
    plain
        .step(&mut net, explore(0.3), &mut rng, &mut sink)
        .unwrap();
    assert!(sink.priorities.iter().all(Option::is_none));
}

#[test]
fn n_step_horizons_fill_up_and_episodes_are_reported_when_they_end() {
    let n_step = 4;
    let mut actor = actor(2, n_step, false, false);
    let mut net = FixedNet::new(1);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut sink = Recorder::default();
    let mut steps = 0u64;
    while actor.rollouts().iter().all(|r| r.episode() < 2) {
        let summary = actor
            .step(&mut net, explore(0.2), &mut rng, &mut sink)
            .unwrap();
        steps += 1;
        let reported_now = sink.episodes.iter().filter(|e| e.1 == steps * 2).count();
        assert_eq!(summary.episodes_ended, reported_now);
    }
    let h = &sink.horizons;
    assert!(h.iter().all(|&x| (1..=n_step as u8).contains(&x)));
    assert!(h.iter().filter(|&&x| usize::from(x) == n_step).count() > h.len() / 2);
    assert!(
        h.iter().any(|&x| usize::from(x) < n_step),
        "episode ends flush short returns"
    );
    // One report per finished episode, from the simulator that flew it, whole.
    for (env, rollout) in actor.rollouts().iter().enumerate() {
        let reported = sink.episodes.iter().filter(|e| e.0 == env).count() as u64;
        assert_eq!(reported, rollout.episode());
    }
    for (_, _, metrics) in &sink.episodes {
        assert!(metrics.steps > 0);
        let done = metrics.arrived + metrics.exited + metrics.unfinished;
        assert_eq!(done as usize, SimConfig::default().flights);
    }
}

/// The seed and the record of an actor's first episode when its network always picks 0.
fn first_episode_always_keeping(config: &RunConfig) -> (u64, Recorder) {
    let mut actor = Actor::for_run(config, 2, 1, 0).unwrap();
    let seed = actor.rollouts()[0].in_flight().seed;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut sink = Recorder::default();
    while sink.episodes.is_empty() {
        actor
            .step(&mut FixedNet::new(0), explore(0.0), &mut rng, &mut sink)
            .unwrap();
    }
    (seed, sink)
}

/// The metrics of `policy` flying scenario `seed` of `config` on its own.
fn fly_seed(config: &RunConfig, seed: u64, policy: &mut dyn Policy) -> EpisodeMetrics {
    let mut env = crate::sim::Env::new(config.sim.clone()).unwrap();
    env.reset(seed).unwrap();
    crate::eval::fly_episode(&mut env, policy, |_, _| {});
    *env.metrics()
}

#[test]
fn a_residual_actor_that_always_keeps_flies_mvps_episode_and_stores_its_own_action() {
    let mut config = RunConfig {
        seed: 4,
        ..RunConfig::default()
    };
    config.train.residual = crate::policy::residual::Residual::Mvp;
    // n-step transitions leave the accumulators late: each must still carry its own
    // step's network action.
    config.dqn.n_step = 3;
    let (seed, sink) = first_episode_always_keeping(&config);
    let mvp = fly_seed(&config, seed, &mut crate::policy::mvp::MvpPolicy::new());
    assert_eq!(sink.episodes[0].2, mvp, "MVP's episode");
    assert!(mvp.turns > 0, "in which MVP manoeuvred");
    assert!(sink.actions.iter().all(|&a| a == 0), "the network chose 0");
    // A correction is its own action, stored as such.
    let mut actor = Actor::for_run(&config, 2, 1, 0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut sink = Recorder::default();
    for _ in 0..5 {
        actor
            .step(&mut FixedNet::new(9), explore(0.0), &mut rng, &mut sink)
            .unwrap();
    }
    assert!(!sink.actions.is_empty() && sink.actions.iter().all(|&a| a == 9));
}

#[test]
fn exploring_behind_the_los_shield_never_flies_an_action_that_creates_a_loss() {
    // Dense traffic (realistic-25, 10-minute episodes); every step every flight
    // prefers the same action, a different one each step. Wherever the preferred
    // action creates a loss of separation keeping would not, another is flown and
    // recorded.
    let mut set = crate::preset::overrides("realistic-25").unwrap();
    set.extend(["sim.duration_min=10.0", "train.shield=los"].map(String::from));
    let config = RunConfig::load(None, &set).unwrap();
    let mut actor = Actor::for_run(&config, 0, 1, 0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut sink = Recorder::default();
    let mut check = crate::policy::shield::LosShield::new(config.train.shield_horizon_s);
    let (mut vetoes, mut steps) = (0, 0u8);
    while sink.episodes.is_empty() {
        let before = actor.rollouts()[0].env().clone();
        check.prepare(&before);
        let favourite = steps % NUM_ACTIONS as u8;
        let seen = sink.actions.len();
        actor
            .step(
                &mut FixedNet::new(favourite),
                explore(0.0),
                &mut rng,
                &mut sink,
            )
            .unwrap();
        let active = (0..before.flights().len()).filter(|&i| before.flights()[i].is_active());
        for (i, &flown) in active.zip(&sink.actions[seen..]) {
            if check.creates_los(&before, i, favourite) {
                vetoes += 1;
                assert_ne!(flown, favourite, "flight {i} at step {steps}");
            }
            assert!(!check.creates_los(&before, i, flown) || flown == favourite);
        }
        steps = steps.wrapping_add(1);
    }
    assert!(
        vetoes > 0,
        "the preferred action led into a loss at least once"
    );
}

/// realistic-10 traffic in 2-minute episodes, with a curriculum from 5 to 15 flights
/// per 10,000 NM^2 at run env step 60.
fn curriculum_config() -> RunConfig {
    let mut set = crate::preset::overrides("realistic-10").unwrap();
    set.extend(
        [
            "sim.duration_min=2.0",
            "train.curriculum=[5.0, 15.0]",
            "train.curriculum_steps=[60]",
        ]
        .map(String::from),
    );
    RunConfig::load(None, &set).unwrap()
}

#[test]
fn the_curriculum_changes_density_on_schedule_and_deterministically() {
    let config = curriculum_config();
    let schedule = Curriculum::of(&config.train).unwrap();
    let fly = || {
        let mut actor = Actor::for_run(&config, 0, 2, 0).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut sink = Recorder::default();
        // (run env steps, density) at every episode start.
        let mut starts = Vec::new();
        for r in actor.rollouts() {
            starts.push((0, r.env().config().density()));
        }
        while actor.run_env_steps() < 200 {
            actor
                .step(&mut FixedNet::new(0), explore(0.3), &mut rng, &mut sink)
                .unwrap();
            for r in actor.rollouts() {
                if r.env().step_count() == 0 {
                    let at = actor.run_env_steps();
                    assert_eq!(r.env().config().density(), schedule.density_at(at));
                    starts.push((at, r.env().config().density()));
                }
            }
        }
        (starts, sink.actions, sink.rewards)
    };
    let (starts, actions, rewards) = fly();
    assert!(starts.iter().any(|s| s.1 == 5.0) && starts.iter().any(|s| s.1 == 15.0));
    assert!(
        starts
            .iter()
            .all(|&(at, d)| d == if at < 60 { 5.0 } else { 15.0 })
    );
    assert_eq!((starts, actions, rewards), fly(), "deterministic");
    // An actor process counts run env steps as its own times the actor count.
    let mut actor = Actor::for_run(&config, 0, 1, 0).unwrap();
    actor.set_step_scale(4);
    let mut sink = Recorder::default();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..10 {
        actor
            .step(&mut FixedNet::new(0), explore(0.0), &mut rng, &mut sink)
            .unwrap();
    }
    assert_eq!(actor.run_env_steps(), 40);
}

/// realistic-25 cut to 10-minute episodes, with `extra` overrides.
fn realistic_25(extra: &[&str]) -> RunConfig {
    let mut set = crate::preset::overrides("realistic-25").unwrap();
    set.push("sim.duration_min=10.0".into());
    set.extend(extra.iter().map(|s| s.to_string()));
    RunConfig::load(None, &set).unwrap()
}

#[test]
fn a_residual_actor_over_mvp_bs_that_always_keeps_flies_mvp_bs_episode() {
    let mut config = realistic_25(&["train.residual=mvp_bs"]);
    config.seed = 4;
    config.dqn.n_step = 3;
    let (seed, sink) = first_episode_always_keeping(&config);
    let bs = fly_seed(
        &config,
        seed,
        &mut crate::policy::mvp_bs::MvpBsPolicy::new(),
    );
    assert_eq!(sink.episodes[0].2, bs, "mvp_bs's episode");
    assert!(bs.turns > 0, "in which mvp_bs manoeuvred");
    let mvp = fly_seed(&config, seed, &mut crate::policy::mvp::MvpPolicy::new());
    assert_ne!(bs, mvp);
    assert!(sink.actions.iter().all(|&a| a == 0), "the network chose 0");
}

#[test]
fn an_inline_resume_over_mvp_bs_replays_the_commands_exactly() {
    let config = realistic_25(&["train.residual=mvp_bs"]);
    let mut actor = Actor::for_run(&config, 0, 1, 0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut sink = Recorder::default();
    for _ in 0..60 {
        actor
            .step(&mut FixedNet::new(0), explore(0.3), &mut rng, &mut sink)
            .unwrap();
    }
    let r = &actor.rollouts()[0];
    assert!(!r.in_flight().commands.is_empty(), "mvp_bs commanded");
    let back = Rollout::resume(
        training_sim(&config, 0),
        Returns::of(&config.dqn),
        config.seed,
        0,
        r.episode(),
        r.in_flight(),
    )
    .unwrap();
    assert_eq!(back.env().obs_all(), r.env().obs_all());
    assert_eq!(back.env().metrics(), r.env().metrics());
    // Without its commands the same actions fly another state.
    let mut bare = r.in_flight().clone();
    bare.commands.clear();
    let lost = Rollout::resume(
        training_sim(&config, 0),
        Returns::of(&config.dqn),
        config.seed,
        0,
        r.episode(),
        &bare,
    )
    .unwrap();
    assert_ne!(lost.env().obs_all(), r.env().obs_all());
}

#[test]
fn the_correction_cost_moves_the_stored_reward_of_corrections_by_exactly_the_cost() {
    // Same seeds, same network, same draws: only the stored rewards may differ.
    let run = |cost: &str| {
        let mut config = realistic_25(&[
            "train.residual=mvp_bs",
            &format!("train.residual_correction_cost={cost}"),
        ]);
        config.dqn.n_step = 1;
        let mut actor = Actor::for_run(&config, 0, 1, 0).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut sink = Recorder::default();
        for _ in 0..40 {
            actor
                .step(&mut FixedNet::new(0), explore(0.5), &mut rng, &mut sink)
                .unwrap();
        }
        sink
    };
    let (free, costly) = (run("0"), run("0.75"));
    assert_eq!(free.actions, costly.actions);
    let (mut kept, mut corrected) = (0, 0);
    for ((&a, &r0), &r1) in free.actions.iter().zip(&free.rewards).zip(&costly.rewards) {
        if a == 0 {
            kept += 1;
            assert_eq!(r1.to_bits(), r0.to_bits(), "a kept step costs nothing");
        } else {
            corrected += 1;
            assert_eq!(r1, r0 + -0.75f32, "a correction costs 0.75");
        }
    }
    assert!(
        kept > 0 && corrected > 0,
        "{kept} kept, {corrected} corrected"
    );
}
