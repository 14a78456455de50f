//! Where a policy's losses of separation come from (docs/results-dense.md, "Anatomy of
//! the losses"): for every LoS event of the policy on seeds 1..EPISODES, how long the two
//! flights had been in the sector, how much warning a straight-line conflict probe gave
//! before it, how crowded the pair's neighbourhood was, and whether `none` loses the same
//! pair on the same scenario. A loss that comes seconds after an entry, or with less
//! warning than a turn takes, is one no resolution policy can be expected to remove.
//!
//! `cargo run --release -p airsep --example los_anatomy -- EPISODES PRESET POLICY [--set K=V ...]`
//! (defaults: 100 episodes, realistic-25, mvp_bs).

mod common;

use airsep::geometry::{Vec2, cpa};
use airsep::policy::{Named, Policy, by_name};
use airsep::sim::dynamics::Bank;
use airsep::sim::{Env, LosEvent};

/// One step's true state of every flight by id: position, velocity, active.
type Snapshot = Vec<(Vec2, Vec2, bool)>;

fn snapshot(env: &Env) -> Snapshot {
    env.flights()
        .iter()
        .map(|f| (f.pos, f.vel, f.is_active()))
        .collect()
}

fn rule(name: &str) -> Box<dyn Policy + Send + Sync> {
    match by_name(name) {
        Some(Named::Rule(p)) => p,
        _ => panic!("{name} is no rule policy"),
    }
}

/// Flies one episode; its LoS events and the state after every step (index = step count).
fn fly(env: &mut Env, p: &mut dyn Policy, seed: u64) -> (Vec<LosEvent>, Vec<Snapshot>) {
    env.reset(seed).expect("scenario");
    let mut snaps = vec![snapshot(env)];
    airsep::eval::fly_episode(env, p, |e, _| snaps.push(snapshot(e)));
    (env.traffic_stats().events.clone(), snaps)
}

/// Counts of `values` in the bins `[edges[k], edges[k+1])` (last bin open).
fn histogram(values: &[f64], edges: &[f64]) -> Vec<usize> {
    let mut h = vec![0; edges.len()];
    for &v in values {
        let k = edges.iter().rposition(|&e| v >= e).unwrap_or(0);
        h[k] += 1;
    }
    h
}

fn print_hist(title: &str, unit: &str, values: &[f64], edges: &[f64]) {
    let h = histogram(values, edges);
    let n = values.len().max(1) as f64;
    println!("\n{title}");
    for (k, c) in h.iter().enumerate() {
        let label = match edges.get(k + 1) {
            Some(hi) => format!("{:>6}-{:<6}{unit}", edges[k], hi),
            None => format!("{:>6}+{:<6} {unit}", edges[k], ""),
        };
        println!("  {label} {c:>6} {:>6.1}%", 100.0 * *c as f64 / n);
    }
}

/// The pair's best miss distance, m: the largest smallest distance over `horizon_s` that
/// any pair of constant commands (track offsets of -90..90 deg in 10 deg steps, speed held
/// or commanded to either limit) given to both flights at once reaches, each turning at the
/// bank rate and changing speed at the acceleration. The other flights are ignored, so a
/// loss this cannot avoid no policy can.
fn best_miss_m(a: (Vec2, Vec2), b: (Vec2, Vec2), bank: &Bank, v_lim: (f64, f64)) -> f64 {
    const DT_S: f64 = 1.0;
    const HORIZON_S: f64 = 180.0;
    let steps = (HORIZON_S / DT_S) as usize;
    let paths = |(p0, v0): (Vec2, Vec2)| -> Vec<Vec<Vec2>> {
        let (v_now, psi0) = (v0.norm(), v0.y.atan2(v0.x));
        let mut out = Vec::new();
        for k in -9..=9 {
            for v_cmd in [v_now, v_lim.0, v_lim.1] {
                let psi_cmd = psi0 + (k as f64 * 10.0).to_radians();
                let (mut p, mut psi, mut v) = (p0, psi0, v_now);
                let mut path = Vec::with_capacity(steps);
                for _ in 0..steps {
                    let turn = bank.g_tan_bank_mps2 / v * DT_S;
                    psi += (psi_cmd - psi).clamp(-turn, turn);
                    v += (v_cmd - v).clamp(-bank.accel_mps2 * DT_S, bank.accel_mps2 * DT_S);
                    p = p + Vec2::new(psi.cos(), psi.sin()) * (v * DT_S);
                    path.push(p);
                }
                out.push(path);
            }
        }
        out
    };
    let (pa, pb) = (paths(a), paths(b));
    let mut best = 0.0f64;
    for x in &pa {
        for y in &pb {
            let mut min2 = f64::INFINITY;
            for (p, q) in x.iter().zip(y) {
                min2 = min2.min((*q - *p).norm2());
                if min2 <= best * best {
                    break;
                }
            }
            best = best.max(min2.sqrt());
        }
    }
    best
}

fn main() {
    let args = common::Args::from_env();
    let episodes = args.episodes(100);
    let preset = args.get(1, "realistic-25");
    let policy = args.get(2, "mvp_bs");
    let cfg = args.config(&preset);
    let mut env = Env::new(cfg.sim.clone()).expect("config");
    let (dt, d_min) = (env.si().dt_s, env.si().d_min_m);
    let lookahead_s = 300.0;
    let (mut none, mut p) = (rule("none"), rule(&policy));

    let (mut ages, mut warnings, mut crowd, mut severity) = (vec![], vec![], vec![], vec![]);
    let (mut in_none, mut initial, mut non_resp, mut hours) = (0usize, 0usize, 0usize, 0.0);
    let mut repeats = 0usize;
    // (loss within 120 s of an entry, avoidable by the pair alone from its first common step)
    let mut reach: Vec<(bool, bool)> = Vec::new();
    let v_lim = (env.si().v_min_mps, env.si().v_max_mps);
    let bank = env.si().bank;
    for seed in 1..=episodes {
        let (none_events, _) = fly(&mut env, none.as_mut(), seed);
        let (events, snaps) = fly(&mut env, p.as_mut(), seed);
        hours += env.traffic_stats().flight_hours();
        let flights = env.flights().to_vec();
        for (k, ev) in events.iter().enumerate() {
            repeats += usize::from(events[..k].iter().any(|e| e.pair == ev.pair));
            let (a, b) = (ev.pair.0 as usize, ev.pair.1 as usize);
            let s = ev.start_step as usize;
            let entry = |i: usize| flights[i].entry_step as usize;
            if entry(a) == 0 && entry(b) == 0 && s < 12 {
                initial += 1;
            }
            non_resp += usize::from(!flights[a].responding || !flights[b].responding);
            ages.push(s.saturating_sub(entry(a).max(entry(b))) as f64 * dt);
            // Warning: the unbroken run of steps before the loss during which a
            // straight-line probe of `lookahead_s` saw the pair closer than d_min.
            let mut t = s;
            while t > 0 {
                let (pa, va, on_a) = snaps[t - 1][a];
                let (pb, vb, on_b) = snaps[t - 1][b];
                if !(on_a && on_b) || cpa(pb - pa, vb - va, lookahead_s).d_m >= d_min {
                    break;
                }
                t -= 1;
            }
            warnings.push((s - t) as f64 * dt);
            if let Some(bank) = &bank {
                let t0 = (0..s)
                    .find(|&k| snaps[k][a].2 && snaps[k][b].2)
                    .unwrap_or(s);
                let (pa, va, _) = snaps[t0][a];
                let (pb, vb, _) = snaps[t0][b];
                let young = (s.saturating_sub(entry(a).max(entry(b))) as f64 * dt) < 120.0;
                reach.push((young, best_miss_m((pa, va), (pb, vb), bank, v_lim) >= d_min));
            }
            let here = snaps[s.min(snaps.len() - 1)][a].0;
            let near = snaps[s.min(snaps.len() - 1)]
                .iter()
                .enumerate()
                .filter(|&(k, &(q, _, on))| {
                    on && k != a && k != b && (q - here).norm() < 2.0 * d_min
                })
                .count();
            crowd.push(near as f64);
            severity.push(1.0 - ev.min_d_m / d_min);
            in_none += usize::from(none_events.iter().any(|e| e.pair == ev.pair));
        }
    }
    let n = ages.len();
    println!(
        "{policy} at {preset}{}: {n} LoS events in {episodes} episodes, {:.1} flight-hours, {:.3} per flight-hour",
        if args.sets().is_empty() {
            String::new()
        } else {
            format!(" ({})", args.sets().join(" "))
        },
        hours,
        n as f64 / hours
    );
    let pct = |k: usize| 100.0 * k as f64 / n.max(1) as f64;
    println!(
        "  also lost by `none` on the same seed: {in_none} ({:.1}%); among the flights present at reset in the first minute: {initial} ({:.1}%); with a non-responding flight: {non_resp} ({:.1}%); a pair's second or later event: {repeats} ({:.1}%)",
        pct(in_none),
        pct(initial),
        pct(non_resp),
        pct(repeats)
    );
    if !reach.is_empty() {
        let count = |young: bool| {
            let all = reach.iter().filter(|r| r.0 == young).count();
            let ok = reach.iter().filter(|r| r.0 == young && r.1).count();
            (all, ok)
        };
        let ((ya, yo), (oa, oo)) = (count(true), count(false));
        println!(
            "  avoidable by the pair alone (best constant commands to both from their first common step): \
             {} of {n} ({:.1}%); within 120 s of an entry {yo} of {ya}, later {oo} of {oa}",
            yo + oo,
            pct(yo + oo)
        );
    }
    print_hist(
        "time since the younger flight entered",
        "s",
        &ages,
        &[0.0, 30.0, 60.0, 120.0, 300.0, 600.0],
    );
    print_hist(
        &format!(
            "warning: unbroken straight-line conflict ({lookahead_s} s probe) before the loss"
        ),
        "s",
        &warnings,
        &[0.0, 5.0, 15.0, 30.0, 60.0, 120.0, 300.0],
    );
    let young: Vec<f64> = ages
        .iter()
        .zip(&warnings)
        .filter(|&(&a, _)| a < 120.0)
        .map(|(_, &w)| w)
        .collect();
    print_hist(
        &format!(
            "warning, for the {} losses within 120 s of an entry",
            young.len()
        ),
        "s",
        &young,
        &[0.0, 5.0, 15.0, 30.0, 60.0, 120.0, 300.0],
    );
    print_hist(
        "other flights within 2 d_min of the pair at the loss",
        "",
        &crowd,
        &[0.0, 1.0, 2.0, 3.0, 5.0],
    );
    print_hist(
        "severity (1 - min d / d_min)",
        "",
        &severity,
        &[0.0, 0.05, 0.1, 0.2, 0.5],
    );
}
