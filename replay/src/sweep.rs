//! Parameter grids for sweeps: `key=start:stop:step` or `key=a,b,c`, every combination in the
//! order the axes were given.

use crate::{Error, Result};

/// One axis of a grid: a `--set` key and its values (as text, exactly as they will be set).
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The key, e.g. `delta_theta_deg`.
    pub key: String,
    /// Its values.
    pub values: Vec<String>,
}

/// Parses `key=start:stop:step` (inclusive, at most 10 000 values) or `key=a,b,c`.
pub fn parse_axis(text: &str) -> Result<Axis> {
    let bad = |why: &str| Error::Settings(format!("--grid {text:?}: {why}"));
    let (key, spec) = text
        .split_once('=')
        .ok_or_else(|| bad("expected key=start:stop:step or key=a,b,c"))?;
    let key = key.trim().to_string();
    let values = if spec.contains(':') {
        let parts: Vec<f64> = spec
            .split(':')
            .map(|p| p.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| bad("start, stop and step must be numbers"))?;
        let [start, stop, step] = parts.as_slice() else {
            return Err(bad("expected start:stop:step"));
        };
        if !(step.is_finite() && *step > 0.0 && start.is_finite() && stop.is_finite())
            || stop < start
        {
            return Err(bad("need a positive step and start ≤ stop"));
        }
        let n = ((stop - start) / step + 1e-9).floor() as u64 + 1;
        if n > 10_000 {
            return Err(bad("more than 10 000 values"));
        }
        // Each value from its index (no accumulated rounding), printed with the decimals of
        // start and step (0.2 + 0.1 is 0.3, not 0.30000000000000004).
        let decimals = spec
            .split(':')
            .map(|p| p.trim().split_once('.').map(|(_, f)| f.len()).unwrap_or(0))
            .max()
            .unwrap_or(0);
        (0..n)
            .map(|i| {
                let text = format!("{:.*}", decimals, start + i as f64 * step);
                if text.contains('.') {
                    text.trim_end_matches('0').trim_end_matches('.').to_string()
                } else {
                    text
                }
            })
            .collect()
    } else {
        spec.split(',')
            .map(|v| v.trim().to_string())
            .filter(|v| !v.is_empty())
            .collect::<Vec<_>>()
    };
    if key.is_empty() || values.is_empty() {
        return Err(bad("no key or no values"));
    }
    for value in &values {
        crate::settings::check_set(&key, value)?;
    }
    Ok(Axis { key, values })
}

/// Every combination of the axes' values, the first axis varying slowest; each combination is
/// the list of `(key, value)` settings.
pub fn combinations(axes: &[Axis]) -> Vec<Vec<(String, String)>> {
    let mut out: Vec<Vec<(String, String)>> = vec![Vec::new()];
    for axis in axes {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                axis.values.iter().map(move |v| {
                    let mut c = prefix.clone();
                    c.push((axis.key.clone(), v.clone()));
                    c
                })
            })
            .collect();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_inclusive_and_free_of_accumulated_rounding() {
        let a = parse_axis("delta_d=0.02:0.10:0.02").unwrap();
        assert_eq!(a.values, ["0.02", "0.04", "0.06", "0.08", "0.1"]);
        let b = parse_axis("delta_theta_deg=2:10:1").unwrap();
        assert_eq!(b.values.len(), 9);
        assert_eq!(parse_axis("roll=0.2, 0.3").unwrap().values, ["0.2", "0.3"]);
        assert_eq!(
            parse_axis("roll=0.2:0.3:0.1").unwrap().values,
            ["0.2", "0.3"]
        );
    }

    #[test]
    fn combinations_vary_the_last_axis_fastest() {
        let axes = [
            parse_axis("delta_theta_deg=3,5").unwrap(),
            parse_axis("delta_d=0.05,0.1").unwrap(),
        ];
        let c = combinations(&axes);
        assert_eq!(c.len(), 4);
        assert_eq!(
            c[1],
            vec![
                ("delta_theta_deg".into(), "3".into()),
                ("delta_d".into(), "0.1".into())
            ]
        );
    }

    #[test]
    fn bad_grids_are_refused() {
        assert!(parse_axis("delta_theta_deg").is_err());
        assert!(parse_axis("delta_theta_deg=5:2:1").is_err());
        assert!(parse_axis("nonsense=1,2").is_err());
        assert!(parse_axis("roll=2").is_err());
    }
}
