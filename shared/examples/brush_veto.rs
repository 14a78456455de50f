//! The sweep behind `mvp_bs_veto`'s horizon (docs/results-dense.md, "mvp_bs_veto"): `mvp_bs`
//! (horizon 0) and `mvp_bs_veto` probing each horizon H given, on the same seeds, in the
//! issue's units, with the share of `mvp_bs`'s commands the veto dropped.
//!
//! `cargo run --release -p airsep --example brush_veto -- EPISODES PRESET H1,H2,.. [--set K=V ...]`
//! (defaults: 100 episodes, realistic-50, horizons 30,60,120 s).

mod common;

use airsep::policy::mvp_bs_veto::MvpBsVetoPolicy;

fn main() {
    let args = common::Args::from_env();
    let episodes = args.episodes(100);
    let preset = args.get(1, "realistic-50");
    let horizons: Vec<f64> = args
        .get(2, "30,60,120")
        .split(',')
        .map(|h| h.parse().expect("horizon, s"))
        .collect();
    let cfg = args.config(&preset);
    println!(
        "{preset}, {episodes} episodes\n| veto horizon (s) | LoS / flight-h | events | severity | arrived / flight | exited / flight | turns / flight-h | commands vetoed |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let cases: Vec<f64> = std::iter::once(0.0).chain(horizons).collect();
    std::thread::scope(|s| {
        let rows: Vec<_> = cases
            .iter()
            .map(|&h| {
                let cfg = &cfg;
                s.spawn(move || {
                    let mut p = MvpBsVetoPolicy::with_horizon(h);
                    let t = common::Traffic::flown(&cfg.sim, &mut p, episodes);
                    format!(
                        "| {} | {:.3} | {} | {:.3} | {:.3} | {:.3} | {:.1} | {:.1}% |",
                        if h > 0.0 {
                            format!("{h}")
                        } else {
                            "none (mvp_bs)".into()
                        },
                        t.get("los_per_flight_hour"),
                        t.events,
                        t.get("los_severity"),
                        t.get("arrived_per_flight"),
                        t.get("exited_per_flight"),
                        t.get("turns_per_flight_hour"),
                        {
                            let (given, vetoed) = p.veto_counts();
                            100.0 * vetoed as f64 / given.max(1) as f64
                        },
                    )
                })
            })
            .collect();
        for r in rows {
            println!("{}", r.join().expect("case thread"));
        }
    });
}
