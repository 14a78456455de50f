//! Scenarios: the sector and the flights' initial states, drawn from (seed, config)
//! (docs/model.md#scenario) or read from a JSON file (docs/architecture.md#tool-file-formats).

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::airspace::{Airspace, AirspaceError};
use crate::config::{ConfigError, SimConfig, Traffic};
use crate::geometry::{Vec2, bearing_rad};
use crate::units::{kt_to_mps, m_to_nm, mps_to_kt, nm_to_m};

/// A flight's state at step 0, SI.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlightInit {
    /// Start position, m.
    pub position: Vec2,
    /// Exit point, m.
    pub target: Vec2,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Compass track, rad in [0, 2pi).
    pub track_rad: f64,
    /// The step at which the flight enters (0: present at reset; later under
    /// continuous traffic, possibly delayed further by the entry separation).
    pub entry_step: u32,
    /// False for a non-responding flight: it flies direct and ignores every policy.
    pub responding: bool,
}

/// A sector and its traffic: the flights present at step 0 and, under continuous
/// traffic, the entry schedule of the later ones.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The sector.
    pub airspace: Airspace,
    /// The flights, by id, in order of entry step.
    pub flights: Vec<FlightInit>,
    /// Seed of the episode's own random stream (surveillance noise).
    pub noise_seed: u64,
}

/// Why a scenario could not be made or read.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The sector could not be made.
    #[error("airspace: {0}")]
    Airspace(#[from] AirspaceError),
    /// Spawning ran out of tries.
    #[error(
        "cannot place flight {flight} of {flights} at least {sep_nm} NM from the others in a \
         {area_nm2:.0} NM^2 sector after {tries} tries: lower `flights` or `spawn_separation_nm`, \
         or raise the area"
    )]
    Spawn {
        /// The flight that could not be placed.
        flight: usize,
        /// Flights asked for.
        flights: usize,
        /// The spawn separation, NM.
        sep_nm: f64,
        /// The sector's area, NM^2.
        area_nm2: f64,
        /// Tries spent on that flight.
        tries: u32,
    },
    /// The file could not be read (the cause is in the message, not chained as a
    /// `source`, so `{:#}` prints it once).
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        cause: std::io::Error,
    },
    /// The file's content is wrong; `field` names where.
    #[error("{path}: field `{field}`: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// The JSON path of the bad value.
        field: String,
        /// What was wrong.
        message: String,
    },
}

/// The sample scenarios [`Scenario::max_flights`] draws on under continuous traffic.
pub const SLOT_SAMPLES: u64 = 256;

impl Scenario {
    /// A scenario of these flights in this sector (noise stream 0).
    pub fn new(airspace: Airspace, flights: Vec<FlightInit>) -> Self {
        Self {
            airspace,
            flights,
            noise_seed: 0,
        }
    }

    /// The scenario of `seed` under `cfg`: a pure function of both.
    pub fn generate(cfg: &SimConfig, seed: u64) -> Result<Self, ScenarioError> {
        cfg.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (min_a, max_a) = cfg.area_range_nm2();
        let nm2 = nm_to_m(1.0) * nm_to_m(1.0);
        let airspace = Airspace::generate(&mut rng, min_a * nm2, max_a * nm2)?;
        let continuous = cfg.traffic() == Traffic::Continuous;
        let n_start = if continuous {
            // The density sets the count (docs/model.md, Realistic traffic).
            (cfg.density() * airspace.area_m2() / nm2 / 10_000.0).round() as usize
        } else {
            cfg.flights
        };
        let mut s = Self::spawn(cfg, &mut rng, airspace, n_start.max(1))?;
        // Everything the thesis scenario does not draw comes from a second stream, so
        // the sector and the step-0 flights stay those of section 2.
        let mut extra = ChaCha8Rng::seed_from_u64(seed);
        extra.set_stream(1);
        if continuous {
            s.add_entries(cfg, &mut extra);
        }
        let share = cfg.non_responding();
        if share > 0.0 {
            for f in &mut s.flights {
                f.responding = extra.random::<f64>() >= share;
            }
        }
        s.noise_seed = extra.random();
        Ok(s)
    }

    /// How many flights an episode of `cfg` may hold, for buffers with a slot a flight
    /// (Python's `VecEnv`): `cfg.flights` for a fixed count. Under continuous traffic the
    /// count is random (the initial flights, set by a random sector's area, and every
    /// Poisson entry), so this is the most of [`SLOT_SAMPLES`] sample scenarios (seeds from
    /// `u64::MAX` down, which training and evaluation do not fly first) plus four times
    /// its square root, a Poisson count's standard deviation at that size: about six
    /// standard deviations above the mean count of the largest sector.
    pub fn max_flights(cfg: &SimConfig) -> Result<usize, ScenarioError> {
        if cfg.traffic() != Traffic::Continuous {
            return Ok(cfg.flights);
        }
        let mut most = 0;
        for k in 0..SLOT_SAMPLES {
            most = most.max(Self::generate(cfg, u64::MAX - k)?.flights.len());
        }
        Ok(most + (4.0 * (most as f64).sqrt()).ceil() as usize)
    }

    /// The mean time a flight entering on the boundary takes to cross the sector, s,
    /// estimated from the sector's own geometry and the speed range (fixed draws).
    pub fn mean_crossing_time_s(airspace: &Airspace, cfg: &SimConfig) -> f64 {
        let mut rng = ChaCha8Rng::seed_from_u64(0x5EC7_0C05);
        let (v_lo, v_hi) = (kt_to_mps(cfg.min_speed_kt), kt_to_mps(cfg.max_speed_kt));
        const DRAWS: usize = 4096;
        let mut sum = 0.0;
        for _ in 0..DRAWS {
            let (entry, target) = entry_and_target(airspace, &mut rng);
            sum += (target - entry).norm() / rng.random_range(v_lo..=v_hi);
        }
        sum / DRAWS as f64
    }

    /// Appends the Poisson entries of continuous traffic (exponential gaps at the rate
    /// that keeps the mean count at the density's N).
    fn add_entries(&mut self, cfg: &SimConfig, rng: &mut ChaCha8Rng) {
        let nm2 = nm_to_m(1.0) * nm_to_m(1.0);
        let n_mean = cfg.density() * self.airspace.area_m2() / nm2 / 10_000.0;
        let rate_per_s = n_mean / Self::mean_crossing_time_s(&self.airspace, cfg);
        let steps = cfg.episode_steps();
        let (v_lo, v_hi) = (kt_to_mps(cfg.min_speed_kt), kt_to_mps(cfg.max_speed_kt));
        let mut t_s = 0.0;
        loop {
            t_s += -(1.0 - rng.random::<f64>()).ln() / rate_per_s;
            // An entry in (k-1, k] x dt joins at the end of step k.
            let step = (t_s / cfg.dt_s).ceil() as u32;
            if step >= steps {
                break;
            }
            let (entry, target) = entry_and_target(&self.airspace, rng);
            self.flights.push(FlightInit {
                position: entry,
                target,
                speed_mps: rng.random_range(v_lo..=v_hi),
                track_rad: bearing_rad(entry, target),
                entry_step: step.max(1),
                responding: true,
            });
        }
    }

    /// The spawn of `n` flights inside `airspace` (docs/model.md#scenario).
    fn spawn(
        cfg: &SimConfig,
        rng: &mut ChaCha8Rng,
        airspace: Airspace,
        n: usize,
    ) -> Result<Self, ScenarioError> {
        let nm2 = nm_to_m(1.0) * nm_to_m(1.0);
        let tol = nm_to_m(cfg.arrival_tolerance_nm());
        let sep = nm_to_m(cfg.spawn_separation_nm);
        let (v_lo, v_hi) = (kt_to_mps(cfg.min_speed_kt), kt_to_mps(cfg.max_speed_kt));
        let mut flights: Vec<FlightInit> = Vec::with_capacity(n);
        for f in 0..n {
            let mut tries = 0;
            let start = loop {
                if tries == cfg.spawn_max_tries {
                    return Err(ScenarioError::Spawn {
                        flight: f,
                        flights: n,
                        sep_nm: cfg.spawn_separation_nm,
                        area_nm2: airspace.area_m2() / nm2,
                        tries,
                    });
                }
                tries += 1;
                let p = airspace.sample_inside(rng);
                if flights
                    .iter()
                    .all(|o| (o.position - p).norm2() >= sep * sep)
                {
                    break p;
                }
            };
            // Any sector has boundary points farther than 5 tol from an inner point unless
            // it is tiny; the bound keeps a pathological config from spinning.
            let mut target = airspace.sample_boundary(rng);
            let mut t_tries = 0;
            while (target - start).norm() < 5.0 * tol {
                t_tries += 1;
                if t_tries > cfg.spawn_max_tries {
                    return Err(ScenarioError::Airspace(AirspaceError::Degenerate));
                }
                target = airspace.sample_boundary(rng);
            }
            let speed = rng.random_range(v_lo..=v_hi);
            flights.push(FlightInit {
                position: start,
                target,
                speed_mps: speed,
                track_rad: bearing_rad(start, target),
                entry_step: 0,
                responding: true,
            });
        }
        Ok(Self::new(airspace, flights))
    }

    /// Reads a scenario file; returns it with the configuration it implies (`base`
    /// overlaid with the file's `"config"` and its flight count).
    pub fn load(path: &Path, base: &SimConfig) -> Result<(Self, SimConfig), ScenarioError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|cause| ScenarioError::Io {
            path: p.clone(),
            cause,
        })?;
        Self::parse(&text, &p, base)
    }

    /// Parses scenario JSON; `origin` names the source in errors.
    pub fn parse(
        text: &str,
        origin: &str,
        base: &SimConfig,
    ) -> Result<(Self, SimConfig), ScenarioError> {
        let invalid = |field: &str, message: String| ScenarioError::Invalid {
            path: origin.to_string(),
            field: field.to_string(),
            message,
        };
        let de = &mut serde_json::Deserializer::from_str(text);
        let file: ScenarioFile = serde_path_to_error::deserialize(de).map_err(|e| {
            let field = e.path().to_string();
            invalid(
                if field == "." { "(root)" } else { &field },
                e.into_inner().to_string(),
            )
        })?;
        let mut cfg = match &file.config {
            None => base.clone(),
            Some(over) => {
                let mut v = serde_json::to_value(base).expect("SimConfig serialises");
                merge(&mut v, over);
                serde_path_to_error::deserialize::<_, SimConfig>(v).map_err(|e| {
                    invalid(&format!("config.{}", e.path()), e.into_inner().to_string())
                })?
            }
        };
        cfg.flights = file.flights.len();
        if cfg.flights == 0 {
            return Err(invalid("flights", "expected at least one flight".into()));
        }
        cfg.validate()
            .map_err(|e| invalid(&format!("config.{}", e.field), e.to_string()))?;
        // Beyond this the geometry's squares overflow into NaN (1e5 NM is 40x the Earth).
        const MAX_COORD_NM: f64 = 1e5;
        for (i, p) in file.airspace.iter().enumerate() {
            if !(p[0].abs() <= MAX_COORD_NM && p[1].abs() <= MAX_COORD_NM) {
                return Err(invalid(
                    &format!("airspace[{i}]"),
                    format!("expected finite coordinates within +-{MAX_COORD_NM} NM, got {p:?}"),
                ));
            }
        }
        let verts: Vec<Vec2> = file
            .airspace
            .iter()
            .map(|p| Vec2::new(nm_to_m(p[0]), nm_to_m(p[1])))
            .collect();
        let airspace =
            Airspace::from_vertices(verts).map_err(|e| invalid("airspace", e.to_string()))?;
        let mut flights: Vec<FlightInit> = Vec::with_capacity(file.flights.len());
        for (i, f) in file.flights.iter().enumerate() {
            let pos = Vec2::new(nm_to_m(f.position[0]), nm_to_m(f.position[1]));
            let tgt = Vec2::new(nm_to_m(f.target[0]), nm_to_m(f.target[1]));
            let entering = f.entry_step > 0;
            // An entering flight starts on the boundary: allow it the same margin as a target.
            let on_or_in = |p: Vec2| airspace.contains(p) || airspace.distance_outside_m(p) <= 1.0;
            let pos_ok = pos.x.is_finite()
                && pos.y.is_finite()
                && if entering {
                    on_or_in(pos)
                } else {
                    airspace.contains(pos)
                };
            if !pos_ok {
                return Err(invalid(
                    &format!("flights[{i}].position"),
                    format!("{:?} NM is outside the airspace", f.position),
                ));
            }
            if !(tgt.x.is_finite() && tgt.y.is_finite()) {
                return Err(invalid(
                    &format!("flights[{i}].target"),
                    "not finite".into(),
                ));
            }
            if !on_or_in(tgt) {
                return Err(invalid(
                    &format!("flights[{i}].target"),
                    format!("{:?} NM is outside the airspace", f.target),
                ));
            }
            if !(f.speed_kt >= cfg.min_speed_kt && f.speed_kt <= cfg.max_speed_kt) {
                return Err(invalid(
                    &format!("flights[{i}].speed_kt"),
                    format!(
                        "expected within [{}, {}] kt, got {}",
                        cfg.min_speed_kt, cfg.max_speed_kt, f.speed_kt
                    ),
                ));
            }
            if !f.track_deg.is_finite() {
                return Err(invalid(
                    &format!("flights[{i}].track_deg"),
                    "not finite".into(),
                ));
            }
            if let Some(prev) = flights.last()
                && prev.entry_step > f.entry_step
            {
                return Err(invalid(
                    &format!("flights[{i}].entry_step"),
                    format!(
                        "expected flights in order of entry step, got {} after {}",
                        f.entry_step, prev.entry_step
                    ),
                ));
            }
            if let Some(j) = flights
                .iter()
                .position(|g| g.entry_step == f.entry_step && (g.position - pos).norm() < 1.0)
            {
                return Err(invalid(
                    &format!("flights[{i}].position"),
                    format!("the same position as flights[{j}]"),
                ));
            }
            flights.push(FlightInit {
                position: pos,
                target: tgt,
                speed_mps: kt_to_mps(f.speed_kt),
                track_rad: crate::units::wrap_2pi(f.track_deg.to_radians()),
                entry_step: f.entry_step,
                responding: f.responding,
            });
        }
        if flights[0].entry_step > 0 {
            return Err(invalid(
                "flights[0].entry_step",
                "expected at least one flight present at step 0".into(),
            ));
        }
        let scenario = Self {
            airspace,
            flights,
            noise_seed: file.noise_seed,
        };
        Ok((scenario, cfg))
    }

    /// The scenario as file JSON (NM, kt, deg), with `cfg` under `"config"`.
    pub fn to_json(&self, cfg: &SimConfig) -> serde_json::Value {
        let file = ScenarioFile {
            airspace: self
                .airspace
                .vertices()
                .iter()
                .map(|v| [m_to_nm(v.x), m_to_nm(v.y)])
                .collect(),
            flights: self
                .flights
                .iter()
                .map(|f| FlightFile {
                    position: [m_to_nm(f.position.x), m_to_nm(f.position.y)],
                    target: [m_to_nm(f.target.x), m_to_nm(f.target.y)],
                    speed_kt: mps_to_kt(f.speed_mps),
                    track_deg: f.track_rad.to_degrees(),
                    entry_step: f.entry_step,
                    responding: f.responding,
                })
                .collect(),
            noise_seed: self.noise_seed,
            config: Some(without_nulls(
                serde_json::to_value(cfg).expect("SimConfig serialises"),
            )),
        };
        serde_json::to_value(file).expect("scenario serialises")
    }
}

/// A continuous-traffic entry point uniform by arc length on the boundary and its
/// target uniform on the part of the boundary at least a third of the perimeter away
/// along it, never on the entry's own edge (the chord would run along the boundary).
fn entry_and_target(airspace: &Airspace, rng: &mut impl Rng) -> (Vec2, Vec2) {
    let per = airspace.perimeter_m();
    loop {
        let s_entry = rng.random::<f64>() * per;
        let s_target = s_entry + per / 3.0 + rng.random::<f64>() * per / 3.0;
        if airspace.edge_at_arc(s_entry) != airspace.edge_at_arc(s_target) {
            return (
                airspace.point_at_arc(s_entry),
                airspace.point_at_arc(s_target),
            );
        }
    }
}

/// The file form of a scenario.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    airspace: Vec<[f64; 2]>,
    flights: Vec<FlightFile>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    config: Option<serde_json::Value>,
    /// The episode's own random stream (surveillance noise); absent means 0.
    #[serde(default, skip_serializing_if = "is_zero_u64")]
    noise_seed: u64,
}

fn is_zero_u64(v: &u64) -> bool {
    *v == 0
}
fn is_zero_u32(v: &u32) -> bool {
    *v == 0
}
fn is_true(v: &bool) -> bool {
    *v
}
fn yes() -> bool {
    true
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FlightFile {
    position: [f64; 2],
    target: [f64; 2],
    speed_kt: f64,
    track_deg: f64,
    /// Step of entry under continuous traffic; absent means present at step 0.
    #[serde(default, skip_serializing_if = "is_zero_u32")]
    entry_step: u32,
    /// False for a non-responding flight; absent means true.
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    responding: bool,
}

/// The object without its null members: options left at their defaults are not
/// written, so a thesis scenario file reads as it always has.
fn without_nulls(v: serde_json::Value) -> serde_json::Value {
    match v {
        serde_json::Value::Object(o) => serde_json::Value::Object(
            o.into_iter()
                .filter(|(_, v)| !v.is_null())
                .map(|(k, v)| (k, without_nulls(v)))
                .collect(),
        ),
        other => other,
    }
}

/// Overlays the keys of `over` onto `base`, recursively for objects.
fn merge(base: &mut serde_json::Value, over: &serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(k) {
                    Some(slot) if slot.is_object() && v.is_object() => merge(slot, v),
                    _ => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (b, o) => *b = o.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_scenario_and_spawn_rules_hold() {
        let cfg = SimConfig::default();
        for seed in 0..50 {
            let a = Scenario::generate(&cfg, seed).unwrap();
            let b = Scenario::generate(&cfg, seed).unwrap();
            assert_eq!(a, b);
            let tol = nm_to_m(cfg.arrival_tolerance_nm());
            for (i, f) in a.flights.iter().enumerate() {
                assert!(a.airspace.contains(f.position));
                assert!((f.target - f.position).norm() >= 5.0 * tol);
                let kt = mps_to_kt(f.speed_mps);
                assert!((400.0..=500.0).contains(&kt));
                assert!((f.track_rad - bearing_rad(f.position, f.target)).abs() < 1e-12);
                for g in &a.flights[..i] {
                    assert!((g.position - f.position).norm() >= nm_to_m(25.0) - 1e-6);
                }
            }
        }
        assert_ne!(
            Scenario::generate(&cfg, 1).unwrap(),
            Scenario::generate(&cfg, 2).unwrap()
        );
    }

    #[test]
    fn impossible_spawn_is_a_clear_error() {
        let cfg = SimConfig {
            spawn_separation_nm: 200.0,
            spawn_max_tries: 100,
            ..Default::default()
        };
        let e = Scenario::generate(&cfg, 3).unwrap_err();
        assert!(matches!(e, ScenarioError::Spawn { .. }), "{e}");
        assert!(e.to_string().contains("spawn_separation_nm"));
    }

    /// The slot bound holds every episode of 4,000 seeds training and evaluation fly
    /// (0..4000, none of the bound's samples) at realistic-10 / 25 / 50, for 10 and 60
    /// minutes, without being loose (under 1.5x the most of them); a fixed count is its
    /// own bound.
    #[test]
    fn max_flights_bounds_the_flights_of_unseen_seeds() {
        for preset in ["realistic-10", "realistic-25", "realistic-50"] {
            for minutes in [10.0, 60.0] {
                let mut cfg = crate::preset::load(Some(preset), None, &[]).unwrap().sim;
                cfg.duration_min = Some(minutes);
                let bound = Scenario::max_flights(&cfg).unwrap();
                let most = (0..4000)
                    .map(|seed| Scenario::generate(&cfg, seed).unwrap().flights.len())
                    .max()
                    .unwrap();
                assert!(most <= bound, "{preset}, {minutes} min: {most} > {bound}");
                assert!(
                    2 * bound < 3 * most,
                    "{preset}, {minutes} min: {bound} for {most}"
                );
            }
        }
        let cfg = SimConfig::with_flights(13);
        assert_eq!(Scenario::max_flights(&cfg).unwrap(), 13);
    }

    #[test]
    fn json_round_trip() {
        let cfg = SimConfig::default();
        let s = Scenario::generate(&cfg, 7).unwrap();
        let text = s.to_json(&cfg).to_string();
        let (back, cfg2) = Scenario::parse(&text, "mem", &cfg).unwrap();
        assert_eq!(cfg2, cfg);
        assert_eq!(back.flights.len(), s.flights.len());
        for (a, b) in back.flights.iter().zip(&s.flights) {
            assert!((a.position - b.position).norm() < 1e-6);
            assert!((a.speed_mps - b.speed_mps).abs() < 1e-9);
        }
    }
}
