//! `airsep-learner render`: one episode drawn like the thesis' Fig. 3.2: the sector, each
//! flight with its separation circle (radius d_min/2, so two circles touch exactly at a
//! loss of separation) and alert circle (radius d_alert/2), coloured clear / alert /
//! conflict, its target and its trail; one step as SVG, or the whole episode as a GIF.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use airsep::eval::fly_episode;

use crate::progress::Progress;
use airsep::sim::Env;

use crate::plot_scene::write_gif;
use crate::render_scene::{layout, scene, snapshot};
use crate::simulate_cmd::{Episode, EpisodeArgs};

/// Flags of `render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    #[command(flatten)]
    pub episode: EpisodeArgs,
    /// Output: FILE.svg (one step) or FILE.gif (the whole episode, one frame per step).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Step drawn in an SVG (0 = right after reset; default: the last step).
    #[arg(long, value_name = "K")]
    pub step: Option<u32>,
    /// Width of the map in pixels.
    #[arg(long, default_value_t = 720, value_name = "PX")]
    pub size: u32,
    /// GIF frame duration in milliseconds.
    #[arg(long, default_value_t = 60, value_name = "MS")]
    pub frame_ms: u32,
}

/// Output kind, from the file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Svg,
    Gif,
}

fn kind_of(path: &Path) -> Result<Kind> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("svg") => Ok(Kind::Svg),
        Some("gif") => Ok(Kind::Gif),
        _ => bail!(
            "--out {}: expected a .svg or .gif file name",
            path.display()
        ),
    }
}

/// Runs `render`.
pub fn run(a: RenderArgs) -> Result<()> {
    let kind = kind_of(&a.out)?;
    if kind == Kind::Gif && a.step.is_some() {
        bail!("--step selects the one step of an SVG; a GIF shows every step");
    }
    if !(200..=4000).contains(&a.size) {
        bail!("--size {}: expected 200 to 4000 pixels", a.size);
    }
    let Episode {
        scenario,
        sim_cfg,
        mut policy,
        origin,
    } = a.episode.prepare()?;
    let mut env = Env::new(sim_cfg)?;
    env.reset_to(&scenario);
    let mut snaps = vec![snapshot(&env)];
    fly_episode(&mut env, policy.as_mut(), |e, _| snaps.push(snapshot(e)));
    let m = env.metrics();
    let last = env.step_count();
    let title = format!(
        "{origin} · policy {} · {} flights · {} conflict pair-steps, min separation {:.1} NM",
        a.episode.policy,
        env.flights().len(),
        m.simultaneous_conflicts,
        m.min_separation_nm
    );
    let l = layout(&env, a.size, title, last);
    if let Some(parent) = a.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("--out {}", a.out.display()))?;
    }
    match kind {
        Kind::Svg => {
            let k = a.step.unwrap_or(last);
            if k > last {
                bail!("--step {k}: the episode has steps 0 to {last}");
            }
            let svg = scene(&l, &snaps, k as usize).to_svg();
            std::fs::write(&a.out, svg).with_context(|| format!("--out {}", a.out.display()))?;
        }
        Kind::Gif => {
            // Thousands of flights make each frame slow to draw: show how far it is.
            let mut progress = Progress::new("render frames", snaps.len() as u64);
            let mut frames = Vec::with_capacity(snaps.len());
            for k in 0..snaps.len() {
                frames.push(scene(&l, &snaps, k).rasterise()?);
                progress.set(k as u64 + 1, String::new);
            }
            progress.finish();
            let delay_cs = (a.frame_ms / 10).clamp(2, u16::MAX as u32) as u16;
            write_gif(&a.out, &frames, l.width, l.height, delay_cs)?;
        }
    }
    println!(
        "{}: {} steps, {} flights, conflicts {} pair-steps / {} pairs",
        a.out.display(),
        last,
        env.flights().len(),
        m.simultaneous_conflicts,
        m.aircraft_conflicts
    );
    Ok(())
}
