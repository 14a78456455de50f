//! The grid of a sweep: `--param NAME=V1,V2,...` values and their cartesian product.

use anyhow::{Result, bail};

/// A swept parameter and its values, in the order given.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Configuration key, as `--set` takes it.
    pub name: String,
    /// Values to try.
    pub values: Vec<String>,
}

/// Parses one `--param NAME=V1,V2,...`.
pub fn parse_param(s: &str) -> Result<Param> {
    let usage = "expected NAME=V1,V2,... such as --param dqn.lr=0.001,0.0005";
    let Some((name, values)) = s.split_once('=') else {
        bail!("--param `{s}`: {usage}")
    };
    let name = name.trim();
    if name.is_empty() || name.contains(|c: char| c.is_whitespace() || c == ',') {
        bail!("--param `{s}`: `{name}` is not a configuration key; {usage}");
    }
    let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
    if values.iter().any(String::is_empty) {
        bail!("--param `{s}`: an empty value; {usage}");
    }
    if matches!(name, "train.env_steps" | "train.minutes") {
        bail!(
            "--param {name}: the budget is set with --env-steps or --minutes, the same for every setting"
        );
    }
    Ok(Param {
        name: name.to_string(),
        values,
    })
}

/// The grid: every combination, the first parameter varying slowest.
pub fn grid(params: &[Param]) -> Vec<Vec<(String, String)>> {
    let mut out: Vec<Vec<(String, String)>> = vec![Vec::new()];
    for p in params {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                p.values.iter().map(move |v| {
                    let mut s = prefix.clone();
                    s.push((p.name.clone(), v.clone()));
                    s
                })
            })
            .collect();
    }
    out
}

/// `NAME=V NAME=V ...`, as the sweep's messages name a setting.
pub fn describe(setting: &[(String, String)]) -> String {
    setting
        .iter()
        .map(|(n, v)| format!("{n}={v}"))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_parse_and_bad_ones_name_the_flag() {
        let p = parse_param("dqn.lr=0.001, 0.0005").unwrap();
        assert_eq!(p.name, "dqn.lr");
        assert_eq!(p.values, ["0.001", "0.0005"]);
        for bad in [
            "dqn.lr",
            "=1,2",
            "dqn.lr=1,,2",
            "dqn.lr=",
            "a b=1",
            "train.minutes=1,2",
        ] {
            let e = parse_param(bad).unwrap_err().to_string();
            assert!(e.contains("--param"), "{bad}: {e}");
        }
    }

    #[test]
    fn grid_is_the_cartesian_product_first_slowest() {
        let g = grid(&[
            Param {
                name: "a".into(),
                values: vec!["1".into(), "2".into()],
            },
            Param {
                name: "b".into(),
                values: vec!["x".into(), "y".into(), "z".into()],
            },
        ]);
        assert_eq!(g.len(), 6);
        assert_eq!(describe(&g[0]), "a=1 b=x");
        assert_eq!(describe(&g[1]), "a=1 b=y");
        assert_eq!(describe(&g[5]), "a=2 b=z");
    }
}
