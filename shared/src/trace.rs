//! Trace files (docs/architecture.md#tool-file-formats): a JSON line per step, the first at reset.

use std::io::Write;

use serde::Serialize;

use crate::sim::{Env, FlightStatus};
use crate::units::{m_to_nm, mps_to_kt};

#[derive(Serialize)]
struct Line<'a> {
    step: u32,
    conflict_pairs: &'a [(u32, u32)],
    flights: Vec<FlightLine<'a>>,
}

#[derive(Serialize)]
struct FlightLine<'a> {
    id: usize,
    x_nm: f64,
    y_nm: f64,
    track_deg: f64,
    speed_kt: f64,
    status: FlightStatus,
    obs: Option<&'a [f32]>,
    action: Option<u8>,
    reward: Option<f32>,
}

/// Writes the line for the current state of `env`; `actions` are those of the step that
/// led to it (None on line 0). The line records the action each flight flew, which under
/// the exit shield (`SimConfig::exit_shield`) may be "direct" instead of the one given.
pub fn write_line(out: &mut impl Write, env: &Env, actions: Option<&[u8]>) -> std::io::Result<()> {
    let flights = env
        .flights()
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let acted = actions.is_some() && env.acted(i);
            FlightLine {
                id: i,
                x_nm: m_to_nm(f.pos.x),
                y_nm: m_to_nm(f.pos.y),
                track_deg: f.track_rad.to_degrees(),
                speed_kt: mps_to_kt(f.speed_mps),
                status: f.status,
                obs: f.is_active().then(|| env.obs(i)),
                action: acted.then(|| env.flown_actions()[i]),
                reward: acted.then(|| env.rewards()[i]),
            }
        })
        .collect();
    let line = Line {
        step: env.step_count(),
        conflict_pairs: env.conflict_pairs(),
        flights,
    };
    serde_json::to_writer(&mut *out, &line).map_err(std::io::Error::other)?;
    out.write_all(b"\n")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;
    use crate::eval::fly_episode;
    use crate::policy::none::NonePolicy;

    #[test]
    fn one_line_per_step_with_nulls_on_line_zero() {
        let mut env = Env::new(SimConfig::default()).unwrap();
        env.reset(3).unwrap();
        let mut buf = Vec::new();
        write_line(&mut buf, &env, None).unwrap();
        fly_episode(&mut env, &mut NonePolicy, |e, a| {
            write_line(&mut buf, e, Some(a)).unwrap()
        });
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len() as u32, env.step_count() + 1);
        assert!(lines[0]["flights"][0]["action"].is_null());
        assert_eq!(lines[0]["flights"][0]["obs"].as_array().unwrap().len(), 35);
        assert_eq!(lines[1]["flights"][0]["action"], 0);
        let last = lines.last().unwrap();
        let done = last["flights"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["status"] != "active");
        assert!(done.unwrap()["obs"].is_null());
    }
}
