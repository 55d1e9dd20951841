//! Parsers for command-line values: comma-separated vectors checked for count and finiteness.

use anyhow::{Context, bail};

/// Parses `n` comma-separated finite numbers; `what` names the flag in errors.
pub fn floats(s: &str, n: usize, what: &str) -> anyhow::Result<Vec<f64>> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != n {
        bail!(
            "{what} needs {n} comma-separated numbers, got {} (`{s}`)",
            parts.len()
        );
    }
    parts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let v: f64 = p
                .parse()
                .with_context(|| format!("{what} value {} `{p}` is not a number", i + 1))?;
            if !v.is_finite() {
                bail!("{what} value {} is {v}; it must be finite", i + 1);
            }
            Ok(v)
        })
        .collect()
}

/// A value parser for clap: a positive finite number.
pub fn positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} must be a positive finite number")),
        Err(e) => Err(e.to_string()),
    }
}

/// A value parser for clap: a non-negative finite number.
pub fn non_negative(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} must be a non-negative finite number")),
        Err(e) => Err(e.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects() {
        assert_eq!(
            floats("1, -2,3e-1", 3, "--q").unwrap(),
            vec![1.0, -2.0, 0.3]
        );
        assert!(
            floats("1,2", 3, "--q")
                .unwrap_err()
                .to_string()
                .contains("needs 3")
        );
        assert!(
            floats("1,NaN,2", 3, "--q")
                .unwrap_err()
                .to_string()
                .contains("finite")
        );
        assert!(
            floats("1,x,2", 3, "--q")
                .unwrap_err()
                .to_string()
                .contains("`x`")
        );
        assert!(positive("0").is_err() && positive("inf").is_err() && positive("0.5").is_ok());
    }
}
