//! The residual policy over MVP (`train.residual = "mvp"`, `"mvp_bs"`, `"mvp_bs_veto"` or
//! `"mvp_bs_arc"`, docs/model.md,
//! Levers for dense traffic): the network's action 0 ("keep") stands for "fly the base's
//! decision for this flight", actions 1-9 override it. The base decides from the same
//! state with the simulator's own MVP settings (the preset's), exactly as `--policy mvp`
//! (or `mvp_bs`) flies, so a network that always picks 0 flies the base's episode. Over
//! `mvp_bs` the base's decision is a continuous command (`Env::step_commands`), flown
//! for the flights whose network action is 0.

use serde::{Deserialize, Serialize};

use super::Policy;
use super::mvp::MvpPolicy;
use super::mvp_bs::MvpBsPolicy;
use super::mvp_bs_arc::MvpBsArcPolicy;
use super::mvp_bs_veto::MvpBsVetoPolicy;
use crate::sim::Env;
use crate::sim::dynamics::Command;

/// What the network's action 0 means.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Residual {
    /// Action 0 is "keep", as everywhere else (the default).
    #[default]
    None,
    /// Action 0 is MVP's action; the others correct it.
    Mvp,
    /// Action 0 is `mvp_bs`'s continuous command; the others correct it. Needs
    /// `sim.dynamics = "bank"`. Appended last: the variant index is the bincode layout.
    #[serde(rename = "mvp_bs")]
    MvpBs,
    /// Action 0 is `mvp_bs_veto`'s continuous command (`mvp_bs` with its brushes vetoed).
    /// Needs bank dynamics; appended after `MvpBs` for the same reason.
    #[serde(rename = "mvp_bs_veto")]
    MvpBsVeto,
    /// Action 0 is `mvp_bs_arc`'s continuous command (`mvp_bs` checked along the arcs,
    /// with its search). Needs bank dynamics; appended last for the same reason.
    #[serde(rename = "mvp_bs_arc")]
    MvpBsArc,
}

impl Residual {
    /// The name as configurations spell it.
    pub fn name(self) -> &'static str {
        match self {
            Residual::None => "none",
            Residual::Mvp => "mvp",
            Residual::MvpBs => "mvp_bs",
            Residual::MvpBsVeto => "mvp_bs_veto",
            Residual::MvpBsArc => "mvp_bs_arc",
        }
    }

    /// Whether action 0 means a base's decision (any residual but `none`).
    pub fn is_set(self) -> bool {
        self != Residual::None
    }

    /// Whether the base flies continuous commands, which need bank dynamics.
    pub fn flies_commands(self) -> bool {
        matches!(
            self,
            Residual::MvpBs | Residual::MvpBsVeto | Residual::MvpBsArc
        )
    }
}

/// The base's decisions for one simulator, refreshed every step: what a residual
/// network's action 0 maps to. MVP keeps per-flight state (it holds a resolution until
/// CPA), so it must see every step of the episode, whichever action the network then takes.
#[derive(Debug, Clone)]
pub struct ResidualBase {
    residual: Residual,
    base: Base,
    actions: Vec<u8>,
}

/// The policy a residual network's action 0 stands for.
#[derive(Debug, Clone)]
enum Base {
    Mvp(MvpPolicy),
    MvpBs(MvpBsPolicy),
    MvpBsVeto(MvpBsVetoPolicy),
    MvpBsArc(Box<MvpBsArcPolicy>),
}

impl Base {
    fn policy(&mut self) -> &mut dyn Policy {
        match self {
            Base::Mvp(p) => p,
            Base::MvpBs(p) => p,
            Base::MvpBsVeto(p) => p,
            Base::MvpBsArc(p) => p.as_mut(),
        }
    }

    fn commands(&self) -> &[Option<Command>] {
        match self {
            Base::Mvp(p) => p.commands(),
            Base::MvpBs(p) => p.commands(),
            Base::MvpBsVeto(p) => p.commands(),
            Base::MvpBsArc(p) => p.commands(),
        }
    }
}

impl Default for ResidualBase {
    fn default() -> Self {
        Self::of(Residual::Mvp).expect("mvp is a residual")
    }
}

impl ResidualBase {
    /// An MVP base with no actions yet; call [`Self::update`] before [`Self::flown`].
    pub fn new() -> Self {
        Self::default()
    }

    /// The base of `residual` (`None` for no residual).
    pub fn of(residual: Residual) -> Option<Self> {
        let base = match residual {
            Residual::None => return None,
            Residual::Mvp => Base::Mvp(MvpPolicy::new()),
            Residual::MvpBs => Base::MvpBs(MvpBsPolicy::new()),
            Residual::MvpBsVeto => Base::MvpBsVeto(MvpBsVetoPolicy::new()),
            Residual::MvpBsArc => Base::MvpBsArc(Box::new(MvpBsArcPolicy::new())),
        };
        Some(Self {
            residual,
            base,
            actions: Vec::new(),
        })
    }

    /// Whether the base flies continuous commands (`mvp_bs`) rather than actions.
    pub fn commands_flown(&self) -> bool {
        self.residual.flies_commands()
    }

    /// The base's decision for every flight of `env`'s current state.
    pub fn update(&mut self, env: &Env) {
        self.actions.clear();
        self.actions.resize(env.flights().len(), 0);
        self.base.policy().act(env, &mut self.actions);
    }

    /// The continuous command flight `i` flies when the network picks `net_action`: the
    /// base's (if it gave one) for action 0 over `mvp_bs`, else none.
    pub fn command(&self, i: usize, net_action: u8) -> Option<Command> {
        if net_action != 0 {
            return None;
        }
        self.base.commands().get(i).copied().flatten()
    }

    /// MVP's action for flight `i` at the last update.
    pub fn base(&self, i: usize) -> u8 {
        self.actions[i]
    }

    /// The simulator action flight `i` flies when the network picks `net_action`.
    pub fn flown(&self, i: usize, net_action: u8) -> u8 {
        if net_action == 0 {
            self.actions[i]
        } else {
            net_action
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;

    #[test]
    fn action_zero_is_mvps_and_the_others_are_their_own() {
        let mut env = Env::new(SimConfig::default()).unwrap();
        env.reset(3).unwrap();
        let mut base = ResidualBase::new();
        let mut direct = MvpPolicy::new();
        let mut want = vec![0u8; env.flights().len()];
        let mut turned = 0;
        while !env.is_over() {
            base.update(&env);
            direct.act(&env, &mut want);
            let acts: Vec<u8> = (0..want.len()).map(|i| base.flown(i, 0)).collect();
            assert_eq!(acts, want);
            turned += acts.iter().filter(|&&a| a != 0).count();
            for i in 0..want.len() {
                assert_eq!(base.flown(i, 7), 7);
            }
            env.step(&acts);
        }
        assert!(turned > 0, "MVP manoeuvred at least once");
    }

    #[test]
    fn names_parse_from_toml() {
        #[derive(Deserialize)]
        struct T {
            r: Residual,
        }
        let t: T = toml::from_str("r = \"mvp\"").unwrap();
        assert_eq!(t.r, Residual::Mvp);
        let t: T = toml::from_str("r = \"mvp_bs\"").unwrap();
        assert_eq!((t.r, t.r.name()), (Residual::MvpBs, "mvp_bs"));
        let t: T = toml::from_str("r = \"mvp_bs_veto\"").unwrap();
        assert_eq!((t.r, t.r.name()), (Residual::MvpBsVeto, "mvp_bs_veto"));
        let t: T = toml::from_str("r = \"mvp_bs_arc\"").unwrap();
        assert_eq!((t.r, t.r.name()), (Residual::MvpBsArc, "mvp_bs_arc"));
        assert!(toml::from_str::<T>("r = \"roa\"").is_err());
        assert_eq!(Residual::default().name(), "none");
    }
}
