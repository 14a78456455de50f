//! The learned policy: each active flight's greedy action from one batched forward pass
//! of the shared Q-network over every flight's own observation (training explores
//! with the same network through `acting::Actor`).

use serde::{Deserialize, Serialize};

use super::arc_probe::ArcProbe;
use super::mvp_bs::needs_bank;
use super::residual::{Residual, ResidualBase};
use super::roa::action_outcome;
use super::shield::{LosShield, ShieldMode, keep_inside_by_value, ranked_by, velocity_after};
use super::{Command, NUM_ACTIONS, Policy, PolicyError};
use crate::acting::explore::greedy;
use crate::config::SimConfig;
use crate::geometry::{Vec2, velocity};
use crate::nn::{Mlp, MlpWorkspace, NnError};
use crate::sim::Env;

/// How a learned policy's network actions become the actions flown: the residual base
/// and the shield (`train.residual`, `train.shield`, `train.shield_horizon_s`; a model
/// file records them so that evaluation flies as training did).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DqnLevers {
    /// What the network's action 0 means.
    pub residual: Residual,
    /// The shield in front of the network.
    pub shield: ShieldMode,
    /// Look-ahead of the LoS shield, s.
    pub shield_horizon_s: f64,
}

impl Default for DqnLevers {
    fn default() -> Self {
        Self {
            residual: Residual::None,
            shield: ShieldMode::None,
            shield_horizon_s: 60.0,
        }
    }
}

impl DqnLevers {
    /// The levers with at least the exit shield (what the `+shield` suffix asks for).
    pub fn with_exit_shield(mut self) -> Self {
        if self.shield == ShieldMode::None {
            self.shield = ShieldMode::Exit;
        }
        self
    }

    /// A short description for logs, e.g. `residual=mvp shield=los/60s`.
    pub fn describe(&self) -> String {
        let shield = match self.shield {
            s if s.probes_los() => {
                format!("{}/{}s", self.shield.name(), self.shield_horizon_s)
            }
            s => s.name().to_string(),
        };
        format!("residual={} shield={shield}", self.residual.name())
    }
}

/// The levers' per-simulator state: MVP's actions (residual) and the intruder lists
/// (LoS shield) of the current step. Training's actors and [`DqnPolicy`] both choose
/// through it, so a policy flies the same way in both.
#[derive(Debug, Clone)]
pub struct LeverState {
    levers: DqnLevers,
    base: Option<ResidualBase>,
    los: Option<LosShield>,
    arc: Option<ArcProbe>,
}

impl LeverState {
    /// The state for `levers`.
    pub fn new(levers: DqnLevers) -> Self {
        Self {
            levers,
            base: ResidualBase::of(levers.residual),
            los: matches!(levers.shield, ShieldMode::Los | ShieldMode::LosBase)
                .then(|| LosShield::new(levers.shield_horizon_s)),
            arc: levers.shield.probes_arcs().then(ArcProbe::default),
        }
    }

    /// The arc shield's horizon in steps of `env`.
    fn arc_steps(&self, env: &Env) -> usize {
        (self.levers.shield_horizon_s / env.si().dt_s).ceil() as usize
    }

    /// The levers.
    pub fn levers(&self) -> &DqnLevers {
        &self.levers
    }

    /// Reads `env`'s current state; call once per step, before choosing.
    pub fn prepare(&mut self, env: &Env) {
        if let Some(b) = &mut self.base {
            b.update(env);
        }
        if let Some(l) = &mut self.los {
            l.prepare(env);
        }
        let k = self.arc_steps(env);
        if let Some(a) = &mut self.arc {
            a.prepare(env, k);
        }
        if self.levers.shield == ShieldMode::LosArcCommit {
            let mut arc = self.arc.take();
            if let Some(a) = &mut arc {
                for (i, f) in env.flights().iter().enumerate() {
                    // `prepare` has just flown every path toward its command in force:
                    // only a flight the base gives another needs a second prediction.
                    let to = self.intent(env, i, 0);
                    if f.is_active() && to != (f.cmd_track_rad, f.cmd_speed_mps) {
                        a.commit(env, i, to);
                    }
                }
            }
            self.arc = arc;
        }
    }

    /// Where flight `i` flies for network action `a` (track rad, speed m/s): the base's
    /// command, or the outcome of the simulator action flown.
    fn intent(&self, env: &Env, i: usize, a: u8) -> (f64, f64) {
        match self.command(i, a) {
            Some(c) => c.applied(&env.si().steps()),
            None => action_outcome(&env.flights()[i], self.flown(i, a), env.si()),
        }
    }

    /// The simulator action flight `i` flies for network action `net_action`.
    pub fn flown(&self, i: usize, net_action: u8) -> u8 {
        self.base
            .as_ref()
            .map_or(net_action, |b| b.flown(i, net_action))
    }

    /// The continuous command flight `i` flies for network action `net_action` (the
    /// `mvp_bs` base's, for action 0), if any.
    pub fn command(&self, i: usize, net_action: u8) -> Option<Command> {
        self.base.as_ref().and_then(|b| b.command(i, net_action))
    }

    /// Whether some network action flies a continuous command (a residual over `mvp_bs`).
    pub fn commands_flown(&self) -> bool {
        self.base.as_ref().is_some_and(ResidualBase::commands_flown)
    }

    /// The velocity flight `i` flies straight on under the residual base's decision (the
    /// command in force without a base), m/s: what `los_base` judges corrections against.
    fn base_velocity(&self, env: &Env, i: usize) -> Vec2 {
        match (&self.base, self.command(i, 0)) {
            (Some(_), Some(c)) => {
                let (track, speed) = c.applied(&env.si().steps());
                velocity(speed, track)
            }
            (Some(b), None) if !b.commands_flown() => velocity_after(env, i, b.base(i)),
            _ => velocity_after(env, i, 0),
        }
    }

    /// The network action flight `i` takes behind the shield when the network prefers
    /// `preferred` and values the actions at `q`: `preferred` if the shield lets it
    /// through, else (residual: MVP's action first) the best-valued one it lets
    /// through; under the LoS shield an action that only stays inside comes next, then
    /// `preferred` (nothing passes). Over `mvp_bs` the base's command (action 0) always
    /// passes: the shields judge discrete actions, and the base is the policy the
    /// corrections are measured against. Under `los_arc` a correction passes only if its
    /// own arc is clean: stricter than `los_base`, which also lets one through where the
    /// base loses too; judged that way along the arcs, corrections lost more
    /// (docs/results-dense.md, "Pairs along the arcs").
    pub fn shielded(&mut self, env: &Env, i: usize, preferred: u8, q: &[f32]) -> u8 {
        match self.levers.shield {
            ShieldMode::None => preferred,
            // The exit shield as it always was (bit for bit) when there is no base.
            ShieldMode::Exit if self.base.is_none() => keep_inside_by_value(env, i, preferred, q),
            shield => {
                let first = [preferred];
                let base = if self.base.is_some() { &[0u8][..] } else { &[] };
                let ranked = ranked_by(q);
                let candidates = || first.iter().chain(base).chain(&ranked).copied();
                // The base's velocity once per flight, not once per candidate.
                let v_base = (shield == ShieldMode::LosBase).then(|| self.base_velocity(env, i));
                let k = self.arc_steps(env);
                // Out of `self` while the closures borrow it: its probe writes a buffer.
                let mut arc = self.arc.take();
                let commanded = |a: u8| a == 0 && self.commands_flown();
                let inside = |a: u8| commanded(a) || !env.would_exit(i, self.flown(i, a));
                let mut safe = |a: u8| {
                    commanded(a)
                        || inside(a)
                            && match (&self.los, shield) {
                                (Some(l), ShieldMode::Los) => {
                                    !l.creates_los(env, i, self.flown(i, a))
                                }
                                (Some(l), ShieldMode::LosBase) => {
                                    a == 0
                                        || !l.creates_los_against(
                                            env,
                                            i,
                                            self.flown(i, a),
                                            v_base.expect("computed under los_base"),
                                        )
                                }
                                // Strict: the correction's own arc must be clean.
                                (_, ShieldMode::LosArc | ShieldMode::LosArcCommit) => {
                                    a == 0
                                        || !arc.as_mut().expect("prepared under los_arc").loses(
                                            env,
                                            i,
                                            self.intent(env, i, a),
                                            k,
                                        )
                                }
                                _ => true,
                            }
                };
                let chosen = candidates()
                    .find(|&a| safe(a))
                    .or_else(|| candidates().find(|&a| inside(a)))
                    .unwrap_or(preferred);
                if let Some(a) = arc
                    .as_mut()
                    .filter(|_| shield == ShieldMode::LosArcCommit && chosen != 0)
                {
                    a.commit(env, i, self.intent(env, i, chosen));
                }
                self.arc = arc;
                chosen
            }
        }
    }
}

/// A network that does not fit the simulator.
#[derive(Debug, thiserror::Error)]
#[error(
    "the network maps {inputs} inputs to {outputs} outputs; this simulator needs \
     {obs_dim} inputs (its observation layout) and {NUM_ACTIONS} outputs (its actions)"
)]
pub struct ShapeMismatch {
    /// The network's input size.
    pub inputs: usize,
    /// The network's output size.
    pub outputs: usize,
    /// The observation size required.
    pub obs_dim: usize,
}

impl ShapeMismatch {
    /// `Ok` when `net` maps `obs_dim` inputs to the [`NUM_ACTIONS`] actions.
    pub fn check(net: &Mlp, obs_dim: usize) -> Result<(), ShapeMismatch> {
        if net.output_dim() != NUM_ACTIONS || net.input_dim() != obs_dim {
            return Err(ShapeMismatch {
                inputs: net.input_dim(),
                outputs: net.output_dim(),
                obs_dim,
            });
        }
        Ok(())
    }
}

/// Acts with a Q-network; `epsilon` 0 (evaluation) is purely greedy.
#[derive(Debug, Clone)]
pub struct DqnPolicy {
    net: Mlp,
    ws: MlpWorkspace,
    batch: Vec<f32>,
    ids: Vec<usize>,
    /// Named with the `+shield` suffix (the levers then have at least the exit shield).
    shield: bool,
    /// Residual base and shield.
    levers: LeverState,
    /// The continuous commands of the last `act` (a residual over `mvp_bs`; else empty).
    commands: Vec<Option<Command>>,
}

impl DqnPolicy {
    /// A greedy policy from a network that maps `obs_dim` inputs to the 10 actions.
    pub fn new(net: Mlp, obs_dim: usize) -> Result<Self, ShapeMismatch> {
        ShapeMismatch::check(&net, obs_dim)?;
        Ok(Self {
            net,
            ws: MlpWorkspace::new(),
            batch: Vec::new(),
            ids: Vec::new(),
            shield: false,
            levers: LeverState::new(DqnLevers::default()),
            commands: Vec::new(),
        })
    }

    /// The same policy behind the exit shield (named `dqn+shield`); a LoS shield of its
    /// levers stays (it includes the exit shield).
    pub fn with_exit_shield(mut self) -> Self {
        self.shield = true;
        self.levers = LeverState::new(self.levers.levers().with_exit_shield());
        self
    }

    /// The same policy with `levers` (a model file's or a checkpoint's); a `+shield`
    /// name already given keeps at least the exit shield.
    pub fn with_levers(mut self, levers: DqnLevers) -> Self {
        let levers = if self.shield {
            levers.with_exit_shield()
        } else {
            levers
        };
        self.levers = LeverState::new(levers);
        self
    }

    /// The levers in force.
    pub fn levers(&self) -> &DqnLevers {
        self.levers.levers()
    }

    /// The network.
    pub fn net(&self) -> &Mlp {
        &self.net
    }

    /// Replaces the weights (same shape), as published by the learner.
    pub fn set_params(&mut self, p: &[f32]) -> Result<(), NnError> {
        self.net.set_params(p)
    }
}

impl Policy for DqnPolicy {
    fn name(&self) -> &str {
        if self.shield { "dqn+shield" } else { "dqn" }
    }

    fn act(&mut self, env: &Env, actions: &mut [u8]) {
        assert_eq!(
            env.obs_dim(),
            self.net.input_dim(),
            "the simulator writes the `{}` observation, the network reads {} floats: \
             set sim.obs_layout to the model's layout",
            env.layout().name(),
            self.net.input_dim()
        );
        self.ids.clear();
        self.batch.clear();
        for (i, f) in env.flights().iter().enumerate() {
            if f.is_active() {
                self.ids.push(i);
                self.batch.extend_from_slice(env.obs(i));
            }
        }
        self.levers.prepare(env);
        self.commands.clear();
        if self.levers.commands_flown() {
            self.commands.resize(env.flights().len(), None);
        }
        if self.ids.is_empty() {
            return;
        }
        self.net
            .forward(&self.batch, self.ids.len(), &mut self.ws)
            .expect("network input checked against the layout at load");
        let q = self.ws.output_slice();
        for (k, &i) in self.ids.iter().enumerate() {
            let values = &q[k * NUM_ACTIONS..(k + 1) * NUM_ACTIONS];
            let chosen = self.levers.shielded(env, i, greedy(values), values);
            actions[i] = self.levers.flown(i, chosen);
            if let Some(c) = self.commands.get_mut(i) {
                *c = self.levers.command(i, chosen);
            }
        }
    }

    fn commands(&self) -> &[Option<Command>] {
        &self.commands
    }

    fn check_config(&self, cfg: &SimConfig) -> Result<(), PolicyError> {
        if self.levers.commands_flown() {
            return needs_bank("dqn (residual over a policy of commands)", cfg);
        }
        if self.levers.levers().shield.probes_arcs() {
            return needs_bank("dqn (behind the los_arc shield)", cfg);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;
    use crate::sim::FlightStatus;
    use rand::SeedableRng;

    /// Exits over `episodes` episodes of an untrained network's greedy policy.
    fn exits(shield: bool, episodes: u64) -> usize {
        let net = Mlp::new(
            &[35, 8, NUM_ACTIONS],
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
        let mut p = DqnPolicy::new(net, 35).unwrap();
        if shield {
            p = p.with_exit_shield();
        }
        assert_eq!(p.name(), if shield { "dqn+shield" } else { "dqn" });
        let mut env = Env::new(SimConfig::default()).unwrap();
        let mut acts = vec![0u8; 10];
        let mut n = 0;
        for seed in 1..=episodes {
            env.reset(seed).unwrap();
            while !env.is_over() {
                p.act(&env, &mut acts);
                env.step(&acts);
            }
            n += env
                .flights()
                .iter()
                .filter(|f| f.status == FlightStatus::Exited)
                .count();
        }
        n
    }

    #[test]
    fn greedy_actions_stay_behind_the_shield() {
        assert!(exits(false, 5) > 0);
        assert_eq!(exits(true, 5), 0);
    }
}

#[cfg(test)]
mod lever_tests {
    use super::*;
    use crate::config::SimConfig;
    use crate::eval::evaluate;
    use crate::policy::mvp::MvpPolicy;
    use crate::policy::mvp_bs::MvpBsPolicy;
    use crate::policy::mvp_bs_veto::MvpBsVetoPolicy;
    use crate::run_config::RunConfig;
    use crate::test_util::{env_with, flight};

    /// realistic-25, cut to 10 minutes so that two episodes stay quick.
    fn realistic_25() -> crate::config::SimConfig {
        let mut set = crate::preset::overrides("realistic-25").unwrap();
        set.push("sim.duration_min=10.0".into());
        RunConfig::load(None, &set).unwrap().sim
    }

    #[test]
    fn a_residual_network_that_always_keeps_flies_mvps_episodes() {
        let cfg = realistic_25();
        let dim = cfg.obs_layout.dim();
        // Every Q-value 0: the greedy action is 0 for every flight.
        let zero = || Mlp::zeros(&[dim, 16, NUM_ACTIONS]).unwrap();
        let residual = DqnLevers {
            residual: Residual::Mvp,
            ..DqnLevers::default()
        };
        let mut p = DqnPolicy::new(zero(), dim).unwrap().with_levers(residual);
        let got = evaluate(&cfg, &mut p, 1, 2, |_, _| {}).unwrap();
        let mvp = evaluate(&cfg, &mut MvpPolicy::new(), 1, 2, |_, _| {}).unwrap();
        assert_eq!(got, mvp);
        assert!(mvp.iter().any(|m| m.turns > 0), "MVP manoeuvred");
        // Without the base the same network only keeps: another episode.
        let mut plain = DqnPolicy::new(zero(), dim).unwrap();
        assert_ne!(evaluate(&cfg, &mut plain, 1, 2, |_, _| {}).unwrap(), mvp);
    }

    #[test]
    fn a_residual_network_over_mvp_bs_that_always_keeps_flies_mvp_bs_episodes() {
        let cfg = realistic_25();
        let dim = cfg.obs_layout.dim();
        let zero = || Mlp::zeros(&[dim, 16, NUM_ACTIONS]).unwrap();
        let over_bs = DqnLevers {
            residual: Residual::MvpBs,
            ..DqnLevers::default()
        };
        let mut p = DqnPolicy::new(zero(), dim).unwrap().with_levers(over_bs);
        assert!(p.check_config(&cfg).is_ok());
        let got = evaluate(&cfg, &mut p, 1, 2, |_, _| {}).unwrap();
        let bs = evaluate(&cfg, &mut MvpBsPolicy::new(), 1, 2, |_, _| {}).unwrap();
        assert_eq!(got, bs);
        assert!(bs.iter().any(|m| m.turns > 0), "mvp_bs manoeuvred");
        // The same levers over discrete MVP fly another episode.
        let mut over_mvp = DqnPolicy::new(zero(), dim).unwrap().with_levers(DqnLevers {
            residual: Residual::Mvp,
            ..DqnLevers::default()
        });
        assert_ne!(evaluate(&cfg, &mut over_mvp, 1, 2, |_, _| {}).unwrap(), bs);
        // Instant turns cannot fly commands: refused, as mvp_bs is.
        let e = p.check_config(&SimConfig::default()).unwrap_err();
        assert!(e.to_string().contains("sim.dynamics"), "{e}");
    }

    #[test]
    fn a_residual_network_over_mvp_bs_veto_that_always_keeps_flies_its_episodes() {
        let mut set = crate::preset::overrides("realistic-50").unwrap();
        set.push("sim.duration_min=10.0".into());
        let cfg = RunConfig::load(None, &set).unwrap().sim;
        let dim = cfg.obs_layout.dim();
        let zero = || Mlp::zeros(&[dim, 16, NUM_ACTIONS]).unwrap();
        let over = |residual| DqnLevers {
            residual,
            ..DqnLevers::default()
        };
        let mut p = DqnPolicy::new(zero(), dim)
            .unwrap()
            .with_levers(over(Residual::MvpBsVeto));
        assert!(p.check_config(&cfg).is_ok());
        let got = evaluate(&cfg, &mut p, 1, 1, |_, _| {}).unwrap();
        let veto = evaluate(&cfg, &mut MvpBsVetoPolicy::new(), 1, 1, |_, _| {}).unwrap();
        assert_eq!(got, veto);
        // In a crowd the veto drops some of mvp_bs's commands: another episode.
        let bs = evaluate(&cfg, &mut MvpBsPolicy::new(), 1, 1, |_, _| {}).unwrap();
        assert_ne!(veto, bs);
        assert!(p.check_config(&SimConfig::default()).is_err());
    }

    /// Two flights northbound at 450 kt, the intruder 8 NM to the east: turning right
    /// 45 degrees (action 4) closes to about 3.5 NM within 60 s, keeping stays at 8.
    fn parallel_pair() -> Env {
        env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(8.0, 0.0, 0.0, 450.0),
        ])
    }

    /// Q-values ranking `order` first to last.
    fn q_ranking(order: &[u8]) -> Vec<f32> {
        let mut q = vec![-100.0f32; NUM_ACTIONS];
        for (rank, &a) in order.iter().enumerate() {
            q[usize::from(a)] = -(rank as f32);
        }
        q
    }

    #[test]
    fn the_los_shield_never_gives_the_action_that_leads_into_los() {
        let env = parallel_pair();
        let los = DqnLevers {
            shield: ShieldMode::Los,
            ..DqnLevers::default()
        };
        let mut state = LeverState::new(los);
        state.prepare(&env);
        let shield = state.los.clone().unwrap();
        assert!(
            shield.creates_los(&env, 0, 4),
            "right 45 closes inside 5 NM"
        );
        assert!(!shield.creates_los(&env, 0, 0) && !shield.creates_los(&env, 0, 7));
        // Preferred, and every other action ranked after it: the shield passes over it.
        for order in [&[4u8, 3, 0][..], &[4, 0], &[4]] {
            let q = q_ranking(order);
            let a = state.shielded(&env, 0, 4, &q);
            assert_ne!(a, 4);
            assert!(!shield.creates_los(&env, 0, a));
        }
        // The next-best safe action is taken, not just any.
        assert_eq!(state.shielded(&env, 0, 4, &q_ranking(&[4, 6, 0])), 6);
        // Without the shield (or with the exit shield only) the network gets its way.
        let mut none = LeverState::new(DqnLevers::default());
        none.prepare(&env);
        assert_eq!(none.shielded(&env, 0, 4, &q_ranking(&[4])), 4);
        let mut exit = LeverState::new(DqnLevers::default().with_exit_shield());
        exit.prepare(&env);
        assert_eq!(exit.shielded(&env, 0, 4, &q_ranking(&[4])), 4);
        // A horizon too short to close the gap lets it through.
        let mut short = LeverState::new(DqnLevers {
            shield_horizon_s: 10.0,
            ..los
        });
        short.prepare(&env);
        assert_eq!(short.shielded(&env, 0, 4, &q_ranking(&[4])), 4);
    }

    #[test]
    fn los_base_judges_corrections_against_the_bases_command() {
        // Head-on at 450 kt, 14 NM apart: keeping loses separation within 60 s, and
        // mvp_bs's resolution (flown straight on) does not.
        use crate::config::Dynamics;
        use crate::sim::Scenario;
        let cfg = SimConfig {
            dynamics: Some(Dynamics::Bank),
            mvp_lookahead_s: Some(300.0),
            mvp_rpz_nm: Some(5.0),
            mvp_margin: Some(1.2),
            mvp_hold_until_cpa: Some(true),
            ..SimConfig::with_flights(2)
        };
        let mut env = Env::new(cfg).unwrap();
        env.reset_to(&Scenario::new(
            crate::test_util::big_square(),
            vec![
                flight(0.0, 0.0, 0.0, 450.0),
                flight(0.0, 14.0, 180.0, 450.0),
            ],
        ));
        let levers = |shield| DqnLevers {
            residual: Residual::MvpBs,
            shield,
            ..DqnLevers::default()
        };
        let (mut los, mut base) = (
            LeverState::new(levers(ShieldMode::Los)),
            LeverState::new(levers(ShieldMode::LosBase)),
        );
        los.prepare(&env);
        base.prepare(&env);
        assert!(base.command(0, 0).is_some(), "mvp_bs resolves the pair");
        // "Faster" stays head-on. Keeping loses too, so `los` lets it through; the
        // base's resolution does not, so `los_base` falls back on the base (action 0).
        let faster = q_ranking(&[8]);
        assert_eq!(los.shielded(&env, 0, 8, &faster), 8);
        assert_eq!(base.shielded(&env, 0, 8, &faster), 0);
        // A correction that clears the intruder as the base does passes both.
        assert_eq!(base.shielded(&env, 0, 4, &q_ranking(&[4])), 4);
        assert_eq!(
            DqnLevers::describe(base.levers()),
            "residual=mvp_bs shield=los_base/60s"
        );
    }

    #[test]
    fn los_arc_passes_no_correction_whose_arc_loses_separation() {
        // Northbound at 450 kt, the intruder 7 NM east: turning right 45 (action 4) swings
        // into it within two minutes along the bank-turn arc, left 45 (7) away from it.
        let env = crate::test_util::bank_env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(7.0, 0.0, 0.0, 450.0),
        ]);
        let levers = |residual| DqnLevers {
            residual,
            shield: ShieldMode::LosArc,
            shield_horizon_s: 120.0,
        };
        let mut arc = LeverState::new(levers(Residual::MvpBsArc));
        arc.prepare(&env);
        let probe = arc.arc.as_mut().unwrap();
        let k = 24;
        let to = |a| action_outcome(&env.flights()[0], a, env.si());
        assert!(probe.loses(&env, 0, to(4), k) && !probe.loses(&env, 0, to(7), k));
        // The base (action 0, nothing to resolve) comes next after the network's choice.
        assert_eq!(arc.shielded(&env, 0, 4, &q_ranking(&[4, 7])), 0);
        assert_eq!(arc.shielded(&env, 0, 7, &q_ranking(&[7])), 7);
        assert_eq!(
            arc.levers().describe(),
            "residual=mvp_bs_arc shield=los_arc/120s"
        );
        // Without a base, "keep" is the fallback; the next clean action otherwise.
        let mut bare = LeverState::new(levers(Residual::None));
        bare.prepare(&env);
        assert_eq!(bare.shielded(&env, 0, 4, &q_ranking(&[4, 7])), 7);
        assert_eq!(bare.shielded(&env, 0, 4, &q_ranking(&[4, 0])), 0);
        // It needs bank dynamics.
        let p = DqnPolicy::new(Mlp::zeros(&[35, 4, NUM_ACTIONS]).unwrap(), 35)
            .unwrap()
            .with_levers(levers(Residual::None));
        let e = p
            .check_config(&SimConfig::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("los_arc") && e.contains("sim.dynamics"), "{e}");
    }

    #[test]
    fn los_arc_commit_judges_a_correction_against_the_corrections_given_before_it() {
        // Northbound at 450 kt, 7 NM apart. Flight 1 turning left 45 (action 7) swings
        // across flight 0's straight path; if flight 0 turns left 45 too, in the same
        // step, the two arcs are the same arc 7 NM apart.
        let env = crate::test_util::bank_env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(7.0, 0.0, 0.0, 450.0),
        ]);
        let levers = |shield| DqnLevers {
            residual: Residual::None,
            shield,
            shield_horizon_s: 120.0,
        };
        let left_then_keep = q_ranking(&[7, 0]);
        let (mut held, mut committed) = (
            LeverState::new(levers(ShieldMode::LosArc)),
            LeverState::new(levers(ShieldMode::LosArcCommit)),
        );
        for s in [&mut held, &mut committed] {
            s.prepare(&env);
            assert_eq!(s.shielded(&env, 0, 7, &left_then_keep), 7);
        }
        // Held: flight 1 is judged against flight 0 flying straight on, and keeps.
        assert_eq!(held.shielded(&env, 1, 7, &left_then_keep), 0);
        assert_eq!(committed.shielded(&env, 1, 7, &left_then_keep), 7);
        // A flight that keeps commits nothing: with flight 0 kept, flight 1's turn is
        // judged against the straight path again.
        committed.prepare(&env);
        assert_eq!(committed.shielded(&env, 0, 0, &q_ranking(&[0])), 0);
        assert_eq!(committed.shielded(&env, 1, 7, &left_then_keep), 0);
        assert_eq!(
            committed.levers().describe(),
            "residual=none shield=los_arc_commit/120s"
        );
        let p = DqnPolicy::new(Mlp::zeros(&[35, 4, NUM_ACTIONS]).unwrap(), 35)
            .unwrap()
            .with_levers(levers(ShieldMode::LosArcCommit));
        let e = p
            .check_config(&SimConfig::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("sim.dynamics"), "{e}");
    }

    #[test]
    fn the_los_shield_acts_in_the_evaluated_policy_too() {
        // A network whose only preference is action 4 (its last bias).
        let sizes = [35, 4, NUM_ACTIONS];
        let mut params = Mlp::zeros(&sizes).unwrap().params();
        let n = params.len();
        params[n - NUM_ACTIONS + 4] = 1.0;
        let net = Mlp::from_params(&sizes, params).unwrap();
        let env = parallel_pair();
        let mut acts = vec![0u8; 2];
        DqnPolicy::new(net.clone(), 35)
            .unwrap()
            .act(&env, &mut acts);
        assert_eq!(acts, [4, 4], "the network's own choice");
        let los = DqnLevers {
            shield: ShieldMode::Los,
            ..DqnLevers::default()
        };
        let mut p = DqnPolicy::new(net, 35).unwrap().with_levers(los);
        p.act(&env, &mut acts);
        assert_ne!(acts[0], 4, "right 45 turns into the intruder");
        assert_eq!(acts[1], 4, "the eastern flight turns away from it");
    }
}
