//! A sweep's grid as plain data: the fields it sets and the values each takes, and what
//! its cells measure. Parsed from `--set` and `[[sweeps]]`; no protocol in sight.

/// One `--set FIELD=V1,V2,...`: a ShiftSpec field and the values it takes.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub field: String,
    pub values: Vec<f64>,
}

impl std::str::FromStr for Axis {
    type Err = String;

    /// `dynamics.actuator_gain=0.9,0.95,0.98`.
    fn from_str(arg: &str) -> Result<Axis, String> {
        let (field, values) = arg.split_once('=').ok_or_else(|| {
            format!("`{arg}`: expected FIELD=V1,V2,... e.g. dynamics.actuator_gain=0.95,0.98")
        })?;
        let field = field.trim();
        if field.is_empty() {
            return Err(format!("`{arg}`: the field name is empty"));
        }
        let values = values
            .split(',')
            .map(|v| {
                v.trim()
                    .parse::<f64>()
                    .map_err(|_| format!("`{arg}`: `{v}` is not a number (field {field})"))
            })
            .collect::<Result<Vec<f64>, String>>()?;
        let mut seen = values.clone();
        seen.sort_by(f64::total_cmp);
        seen.dedup();
        if seen.len() != values.len() {
            return Err(format!("`{arg}`: a value of {field} is listed twice"));
        }
        Ok(Axis {
            field: field.to_string(),
            values,
        })
    }
}

impl std::fmt::Display for Axis {
    /// The `--set` argument it parses from; values print in Rust's shortest round-trip form.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let values: Vec<String> = self.values.iter().map(f64::to_string).collect();
        write!(f, "{}={}", self.field, values.join(","))
    }
}

/// What a cell measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SweepMode {
    /// Zero shot and own inverse of each single the ShiftSpec holds.
    Singles,
    /// The protocol's held-out arms.
    Arms,
}
