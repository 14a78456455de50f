//! `mvp_bs` and the command path it flies through, against behaviour: separation kept
//! where no manoeuvre loses it, commands off the 15-degree grid, speed clamped, the
//! response delay applied to commands, and the refusal under instant turns.

use super::*;
use crate::eval::fly_episode;
use crate::policy::none::NonePolicy;
use crate::sim::{FlightInit, Scenario};
use crate::test_util::{big_square, flight};
use crate::units::kt_to_mps;

/// Bank dynamics with BlueSky's MVP settings (the realistic presets' values).
fn bank_cfg(n: usize) -> SimConfig {
    SimConfig {
        dynamics: Some(Dynamics::Bank),
        mvp_lookahead_s: Some(300.0),
        mvp_rpz_nm: Some(5.0),
        mvp_margin: Some(1.05),
        mvp_hold_until_cpa: Some(true),
        ..SimConfig::with_flights(n)
    }
}

fn env_of(cfg: SimConfig, flights: Vec<FlightInit>) -> Env {
    let mut env = Env::new(cfg).unwrap();
    env.reset_to(&Scenario::new(big_square(), flights));
    env
}

fn head_on() -> Vec<FlightInit> {
    vec![
        flight(0.0, 0.0, 0.0, 450.0),
        flight(0.0, 60.0, 180.0, 450.0),
    ]
}

#[test]
fn a_head_on_pair_keeps_separation_where_no_manoeuvre_loses_it() {
    let mut env = env_of(bank_cfg(2), head_on());
    fly_episode(&mut env, &mut NonePolicy, |_, _| {});
    assert!(env.metrics().min_separation_nm < 1.0, "{:?}", env.metrics());
    let mut env = env_of(bank_cfg(2), head_on());
    fly_episode(&mut env, &mut MvpBsPolicy::new(), |_, _| {});
    let m = env.metrics();
    assert!(m.min_separation_nm >= 5.0, "{m:?}");
    assert_eq!(env.traffic_stats().events.len(), 0);
    assert_eq!(m.arrived, 2, "{m:?}");
}

#[test]
fn commands_are_continuous_not_multiples_of_the_turn_step() {
    let mut env = env_of(bank_cfg(2), head_on());
    let mut p = MvpBsPolicy::new();
    let mut actions = vec![0u8; 2];
    let step_rad = 15f64.to_radians();
    let mut off_grid = 0;
    let mut given = 0;
    while !env.is_over() {
        p.act(&env, &mut actions);
        for (i, c) in p.commands().iter().enumerate() {
            if let Some(c) = c {
                given += 1;
                // Relative to the flown track, an action turns by a multiple of 15 deg.
                let turn = wrap_pi(c.track_rad - env.flights()[i].track_rad).abs();
                let rem = turn % step_rad;
                if rem.min(step_rad - rem) > 0.5f64.to_radians() {
                    off_grid += 1;
                }
            }
        }
        env.step_commands(&actions, p.commands());
    }
    assert!(given > 0 && off_grid * 2 > given, "{off_grid} of {given}");
}

#[test]
fn a_command_sets_the_commands_with_speed_clamped_and_the_delay_applied() {
    let cfg = SimConfig {
        response_delay_s: Some(10.0),
        ..bank_cfg(1)
    };
    let mut env = env_of(cfg, vec![flight(0.0, 0.0, 0.0, 450.0)]);
    let c = Command {
        track_rad: 0.3,
        speed_mps: kt_to_mps(900.0),
    };
    // 10 s at dt 5 s: the command acts on the third step, not before.
    env.step_commands(&[0], &[Some(c)]);
    env.step_commands(&[0], &[None]);
    assert_eq!(env.flights()[0].cmd_track_rad, 0.0);
    env.step(&[0]);
    let f = env.flights()[0];
    assert_eq!(f.cmd_track_rad, 0.3);
    assert_eq!(f.cmd_speed_mps, env.si().v_max_mps);
    assert!(
        f.track_rad > 0.0 && f.track_rad < 0.3,
        "turns at a finite rate"
    );
    assert_eq!(env.metrics().turns, 1);
}

#[test]
fn refused_under_instant_turns_naming_the_policy_and_the_field() {
    let p = MvpBsPolicy::new();
    let e = p
        .check_config(&SimConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("mvp_bs") && e.contains("sim.dynamics"), "{e}");
    assert!(p.check_config(&bank_cfg(10)).is_ok());
}

#[test]
fn its_own_margin_widens_its_resolution_and_leaves_mvps_alone() {
    let min_sep = |cfg: SimConfig, p: &mut dyn Policy| {
        let mut env = env_of(cfg, head_on());
        fly_episode(&mut env, p, |_, _| {});
        env.metrics().min_separation_nm
    };
    let wide = SimConfig {
        mvp_bs_margin: Some(1.6),
        ..bank_cfg(2)
    };
    let (bs_narrow, bs_wide) = (
        min_sep(bank_cfg(2), &mut MvpBsPolicy::new()),
        min_sep(wide.clone(), &mut MvpBsPolicy::new()),
    );
    // Aimed at 5 NM x 1.6 instead of x 1.05, the pair passes well over a mile wider.
    assert!(bs_wide > bs_narrow + 1.0, "{bs_narrow} -> {bs_wide}");
    let mvp = |cfg| min_sep(cfg, &mut crate::policy::mvp::MvpPolicy::default());
    assert_eq!(mvp(bank_cfg(2)), mvp(wide));
    let bad = SimConfig {
        mvp_bs_margin: Some(0.9),
        ..bank_cfg(2)
    };
    let err = Env::new(bad).unwrap_err().to_string();
    assert!(
        err.contains("mvp_bs_margin") && err.contains("[1, 10]"),
        "{err}"
    );
}
