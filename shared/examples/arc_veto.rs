//! The sweep behind `mvp_bs_arc`'s horizons (docs/results-dense.md, "Probes along the
//! arcs"): `mvp_bs_veto` (straight probes, 60 s) beside `mvp_bs_arc` at each pair of veto
//! and search horizons given, on the same seeds, in the units, with the share of
//! `mvp_bs`'s commands vetoed and the flight-steps searched (and given a clean command).
//!
//! `cargo run --release -p airsep --example arc_veto -- EPISODES PRESET V/S,V/S,.. [--set K=V ...]`
//! (defaults: 100 episodes, realistic-50, `45/0,45/90`: veto 45 s, search off or 90 s); a
//! case `V/S/single` flies it without the pair search, `V/S/xE` with the exit guard over
//! E s, `V/S/held` with intents held (each probe flies the others toward their commands in
//! force: the base before stop 24); suffixes combine (`45/90/held/x60`).

mod common;

use airsep::policy::Policy;
use airsep::policy::mvp_bs_arc::MvpBsArcPolicy;
use airsep::policy::mvp_bs_veto::MvpBsVetoPolicy;

fn main() {
    let args = common::Args::from_env();
    let episodes = args.episodes(100);
    let preset = args.get(1, "realistic-50");
    let cases: Vec<(f64, f64, bool, f64, bool)> = std::iter::once("0".to_string())
        .chain(args.get(2, "45/0,45/90").split(',').map(String::from))
        .map(|c| {
            let parts: Vec<&str> = c.split('/').collect();
            let horizon = |k: usize| {
                parts
                    .get(k)
                    .map_or(0.0, |h| h.parse::<f64>().expect("horizon, s"))
            };
            let (veto_s, search_s) = (horizon(0), horizon(1));
            let rest = parts.get(2..).unwrap_or_default();
            let single = rest.contains(&"single");
            let commit = !rest.contains(&"held");
            let exit_s = rest
                .iter()
                .find_map(|r| r.strip_prefix('x'))
                .map_or(0.0, |e| e.parse().expect("exit horizon, s"));
            (veto_s, search_s, !single, exit_s, commit)
        })
        .collect();
    let cfg = args.config(&preset);
    println!(
        "{preset}, {episodes} episodes\n| policy | LoS / flight-h | events | severity | arrived / flight | exited / flight | extra NM / arrived | turns / flight-h | commands vetoed | searched / found | paired / found | exiting / kept in |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    std::thread::scope(|s| {
        let rows: Vec<_> = cases
            .iter()
            .enumerate()
            .map(|(k, &(veto_s, search_s, pairs, exit_s, commit))| {
                let cfg = &cfg;
                s.spawn(move || {
                    // The first case is mvp_bs_veto itself.
                    let arc = MvpBsArcPolicy::with_horizons(veto_s, search_s)
                        .with_exit_guard(exit_s)
                        .with_commit(commit);
                    let (mut straight, mut arc) = (
                        MvpBsVetoPolicy::new(),
                        if pairs { arc } else { arc.without_pair_search() },
                    );
                    let p: &mut dyn Policy = if k == 0 { &mut straight } else { &mut arc };
                    let t = common::Traffic::flown(&cfg.sim, p, episodes);
                    let c = arc.counts();
                    let (given, vetoed) = if k == 0 {
                        straight.veto_counts()
                    } else {
                        (c.given, c.vetoed)
                    };
                    format!(
                        "| {} | {:.3} | {} | {:.3} | {:.3} | {:.3} | {:.2} | {:.1} | {:.1}% | {} / {} | {} / {} | {} / {} |",
                        if k == 0 {
                            "mvp_bs_veto (straight, 60 s)".to_string()
                        } else {
                            format!(
                                "mvp_bs_arc, veto {veto_s} s, search {search_s} s{}{}{}",
                                if pairs { "" } else { ", no pair search" },
                                if commit { "" } else { ", intents held (before stop 24)" },
                                if exit_s > 0.0 { format!(", exit guard {exit_s} s") } else { String::new() }
                            )
                        },
                        t.get("los_per_flight_hour"),
                        t.events,
                        t.get("los_severity"),
                        t.get("arrived_per_flight"),
                        t.get("exited_per_flight"),
                        t.get("extra_nm_per_flight"),
                        t.get("turns_per_flight_hour"),
                        100.0 * vetoed as f64 / given.max(1) as f64,
                        c.searched,
                        c.found,
                        c.paired,
                        c.paired_found,
                        c.exiting,
                        c.kept_in,
                    )
                })
            })
            .collect();
        for r in rows {
            println!("{}", r.join().expect("case thread"));
        }
    });
}
