//! The exit shield for policies: a one-step look-ahead that keeps a policy from flying
//! a flight out of the sector (not in the thesis; an option of `eval`, `simulate`,
//! `render` and of training's exploration, `train.exit_shield`).
//!
//! Exits are what separate the policies once conflicts are solved: avoiding an intruder
//! next to the boundary, a flight turns away and leaves. The shield replaces an action
//! that would leave the sector in the next step with the policy's next choice that does
//! not: for Q-value policies the next-best Q-value, for the others "direct", which never
//! leaves a convex sector (the segment to a target inside it stays inside). Separation is
//! then still the policy's own, and the shield's overrides are counted in the action mix.
//! The decision itself is [`crate::sim::shield::keep_inside`], shared with the
//! simulator's `sim.exit_shield`.

use serde::{Deserialize, Serialize};

use super::roa::{Neighbours, action_outcome};
use super::{NUM_ACTIONS, Policy};
use crate::geometry::{Vec2, cpa, velocity};
use crate::sim::Env;
use crate::sim::shield::keep_inside;

/// Which shield a learned policy flies behind (`train.shield`, recorded in model files).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShieldMode {
    /// No shield (the default).
    #[default]
    None,
    /// The exit shield: no action that leaves the sector in the next step.
    Exit,
    /// The exit shield plus the LoS shield ([`LosShield`]): no action that leaves the
    /// sector, nor one that creates a loss of separation keeping would not.
    Los,
    /// As `Los`, but a correction is judged against the residual base's decision rather
    /// than the command in force: no correction may lose separation where the base would
    /// not (without a residual, the same as `Los`). Appended: the variant index is the
    /// bincode layout of model files.
    #[serde(rename = "los_base")]
    LosBase,
    /// Over a residual base: no correction whose bank-turn arc ([`super::arc_probe`])
    /// loses separation from an intruder within the horizon, whether the base's would or
    /// not (the base's decision always passes). Needs bank dynamics. Appended for the
    /// same reason.
    #[serde(rename = "los_arc")]
    LosArc,
    /// As `LosArc`, with intents committed, as `mvp_bs_arc` commits them: every flight's
    /// path in the probe is the base's decision of this step, and each flight's shielded
    /// choice replaces it, in flight order, before the next flight is judged. `los_arc`
    /// judges each correction against the commands in force, which the base's own
    /// decisions of the same step have already replaced. Appended.
    #[serde(rename = "los_arc_commit")]
    LosArcCommit,
}

impl ShieldMode {
    /// The name as configurations spell it.
    pub fn name(self) -> &'static str {
        match self {
            ShieldMode::None => "none",
            ShieldMode::Exit => "exit",
            ShieldMode::Los => "los",
            ShieldMode::LosBase => "los_base",
            ShieldMode::LosArc => "los_arc",
            ShieldMode::LosArcCommit => "los_arc_commit",
        }
    }

    /// Whether the shield probes losses of separation (and so has a horizon).
    pub fn probes_los(self) -> bool {
        matches!(
            self,
            ShieldMode::Los | ShieldMode::LosBase | ShieldMode::LosArc | ShieldMode::LosArcCommit
        )
    }

    /// Whether the shield probes bank-turn arcs (and so needs bank dynamics).
    pub fn probes_arcs(self) -> bool {
        matches!(self, ShieldMode::LosArc | ShieldMode::LosArcCommit)
    }
}

/// The LoS shield: flying an action's commanded track and speed in a straight line for
/// `horizon_s`, against every intruder in detection range flying straight on at its
/// surveilled velocity, would the pair come closer than the minimum separation where
/// "keep" (the command in force) would not? Only losses the action *creates* are
/// vetoed: a flight already on a collision course may still fly anything that does
/// not add one.
#[derive(Debug, Clone, Default)]
pub struct LosShield {
    nb: Neighbours,
    horizon_s: f64,
}

impl LosShield {
    /// A shield looking `horizon_s` ahead.
    pub fn new(horizon_s: f64) -> Self {
        Self {
            nb: Neighbours::default(),
            horizon_s,
        }
    }

    /// Reads the intruders of `env`'s current state; call once per step before
    /// [`Self::creates_los`].
    pub fn prepare(&mut self, env: &Env) {
        self.nb.build(env);
    }

    /// Whether simulator action `a` of flight `i` creates a loss of separation within
    /// the horizon that keeping would not.
    pub fn creates_los(&self, env: &Env, i: usize, a: u8) -> bool {
        if a == 0 {
            return false;
        }
        self.creates_los_against(env, i, a, velocity_after(env, i, 0))
    }

    /// Whether simulator action `a` of flight `i` creates a loss of separation within
    /// the horizon that flying `v_ref` (m/s) straight on would not.
    pub fn creates_los_against(&self, env: &Env, i: usize, a: u8, v_ref: Vec2) -> bool {
        let f = &env.flights()[i];
        let v_a = velocity_after(env, i, a);
        let seen = env.seen_flights();
        let loses = |r, w| cpa(r, w, self.horizon_s).d_m < env.si().d_min_m;
        self.nb.of(i).iter().any(|&j| {
            let g = &seen[j as usize];
            let r = g.pos - f.pos;
            loses(r, g.vel - v_a) && !loses(r, g.vel - v_ref)
        })
    }
}

/// The velocity flight `i` of `env` flies straight on after simulator action `a`, m/s.
pub fn velocity_after(env: &Env, i: usize, a: u8) -> Vec2 {
    let (track, speed) = action_outcome(&env.flights()[i], a, env.si());
    velocity(speed, track)
}

/// Action 1, "direct": the fallback of policies that do not rank their actions.
const DIRECT: u8 = 1;

/// The action flight `i` flies behind the shield when its policy values the actions at
/// `q`: `preferred` if it stays inside, else the best-valued one that does, else
/// `preferred` (every action leaves).
pub fn keep_inside_by_value(env: &Env, i: usize, preferred: u8, q: &[f32]) -> u8 {
    keep_inside(env, i, preferred, ranked_by(q)).unwrap_or(preferred)
}

/// Actions ordered by decreasing value of `q` (first index on ties).
pub fn ranked_by(q: &[f32]) -> [u8; NUM_ACTIONS] {
    let mut order: [u8; NUM_ACTIONS] = std::array::from_fn(|a| a as u8);
    order.sort_by(|&a, &b| q[usize::from(b)].total_cmp(&q[usize::from(a)]));
    order
}

/// Any policy behind the exit shield, falling back on "direct".
pub struct Shielded<P> {
    inner: P,
    name: String,
}

impl<P: Policy> Shielded<P> {
    /// `inner` behind the shield; its name gains a `+shield` suffix.
    pub fn new(inner: P) -> Self {
        let name = format!("{}+shield", inner.name());
        Self { inner, name }
    }
}

impl<P: Policy> Policy for Shielded<P> {
    fn name(&self) -> &str {
        &self.name
    }

    fn reads_observations(&self) -> bool {
        self.inner.reads_observations()
    }

    fn act(&mut self, env: &Env, actions: &mut [u8]) {
        self.inner.act(env, actions);
        for (i, f) in env.flights().iter().enumerate() {
            if f.is_active() {
                actions[i] = keep_inside(env, i, actions[i], [DIRECT]).unwrap_or(actions[i]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;
    use crate::policy::none::NonePolicy;
    use crate::sim::FlightStatus;

    /// Flies `policy` on seeds 1..=n; returns (exits, arrivals).
    fn fly(policy: &mut dyn Policy, n: u64) -> (u32, u32) {
        fly_in(SimConfig::default(), policy, n)
    }

    fn fly_in(cfg: SimConfig, policy: &mut dyn Policy, n: u64) -> (u32, u32) {
        let mut env = Env::new(cfg).unwrap();
        let mut acts = vec![0u8; 64];
        let (mut exits, mut arrivals) = (0, 0);
        for seed in 1..=n {
            env.reset(seed).unwrap();
            while !env.is_over() {
                policy.act(&env, &mut acts);
                env.step(&acts);
            }
            for f in env.flights() {
                exits += u32::from(f.status == FlightStatus::Exited);
                arrivals += u32::from(f.status == FlightStatus::Arrived);
            }
        }
        (exits, arrivals)
    }

    /// Always turns right 45: flights circle and many leave the sector.
    struct Spinner;
    impl Policy for Spinner {
        fn name(&self) -> &str {
            "spinner"
        }
        fn act(&mut self, _: &Env, actions: &mut [u8]) {
            actions.fill(4);
        }
    }

    #[test]
    fn the_shield_stops_exits_a_policy_would_cause() {
        let (exits, _) = fly(&mut Spinner, 5);
        assert!(exits > 5, "the spinner loses flights: {exits}");
        let mut shielded = Shielded::new(Spinner);
        assert_eq!(shielded.name(), "spinner+shield");
        let (exits, arrivals) = fly(&mut shielded, 5);
        assert_eq!(exits, 0);
        assert!(arrivals > 0);
        // A policy that never exits is left alone.
        assert_eq!(
            fly(&mut Shielded::new(NonePolicy), 3),
            fly(&mut NonePolicy, 3)
        );
    }

    #[test]
    fn shielded_dynamics_fly_direct_instead_of_leaving() {
        let cfg = SimConfig {
            exit_shield: true,
            ..SimConfig::default()
        };
        let (exits, arrivals) = fly_in(cfg.clone(), &mut Spinner, 5);
        assert_eq!(exits, 0);
        assert!(arrivals > 0);
        // The metrics count the action flown: "direct", which the spinner never chose.
        let mut env = Env::new(cfg).unwrap();
        env.reset(1).unwrap();
        let acts = vec![4u8; env.flights().len()];
        while !env.is_over() {
            env.step(&acts);
        }
        assert!(env.metrics().action_counts[1] > 0);
        // Off by default: the same flights leave.
        assert!(fly(&mut Spinner, 5).0 > 0);
    }

    #[test]
    fn would_exit_matches_the_next_step() {
        let mut env = Env::new(SimConfig::default()).unwrap();
        let mut checked = 0;
        for seed in 1..=5 {
            env.reset(seed).unwrap();
            let mut acts = vec![4u8; env.flights().len()];
            while !env.is_over() {
                let active: Vec<usize> = (0..env.flights().len())
                    .filter(|&i| env.flights()[i].is_active())
                    .collect();
                let predicted: Vec<bool> = active.iter().map(|&i| env.would_exit(i, 4)).collect();
                acts.fill(4);
                env.step(&acts);
                for (&i, &p) in active.iter().zip(&predicted) {
                    assert_eq!(
                        p,
                        env.flights()[i].status == FlightStatus::Exited,
                        "seed {seed}"
                    );
                    checked += usize::from(p);
                }
            }
        }
        assert!(checked > 0, "some exits were predicted");
    }

    #[test]
    fn ranking_orders_by_value() {
        let q = [0.0, 3.0, -1.0, 3.0, 2.0, 0.5, 0.0, 0.0, -2.0, 1.0];
        assert_eq!(ranked_by(&q), [1, 3, 4, 9, 5, 0, 6, 7, 2, 8]);
    }
}
