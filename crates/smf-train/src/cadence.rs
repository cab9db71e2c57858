//! A stage cadence (steps between evaluations or checkpoints, a ramp's length, where a
//! learning-rate milestone falls): a whole number counts steps (`eval_every = 32`); a number
//! written with a decimal point is a fraction of the stage's `steps` (`eval_every = 0.5`: twice a
//! stage), rounded to the nearest step and at least one step when above 0. So a config written
//! for one stage length keeps its shape at another.

/// Steps, or a fraction of the stage's steps.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(untagged, expecting = "a whole number of steps, or a fraction of the stage's steps in [0, 1] written with a decimal point (e.g. 32 or 0.5)")]
pub enum Cadence {
    /// This many steps.
    Steps(u64),
    /// This share of the stage's steps.
    Fraction(f64),
}

impl Default for Cadence {
    fn default() -> Self {
        Cadence::Steps(0)
    }
}

impl From<u64> for Cadence {
    fn from(steps: u64) -> Self {
        Cadence::Steps(steps)
    }
}

impl Cadence {
    /// The cadence in steps of a stage of `steps` steps.
    pub fn of(self, steps: u64) -> u64 {
        match self {
            Cadence::Steps(n) => n,
            Cadence::Fraction(f) if f > 0.0 => ((f * steps as f64).round() as u64).max(1),
            Cadence::Fraction(_) => 0,
        }
    }

    /// A fraction must lie in [0, 1]; the error names `key`.
    pub fn validate(self, key: &str) -> Result<(), String> {
        match self {
            Cadence::Fraction(f) if !(f.is_finite() && (0.0..=1.0).contains(&f)) => Err(format!(
                "{key} = {f}: a fraction of the stage's steps must be in [0, 1] (a whole number, written without a decimal point, counts steps)"
            )),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize, serde::Serialize)]
    struct T {
        c: Cadence,
    }

    fn parse(text: &str) -> Result<Cadence, String> {
        toml::from_str::<T>(text).map(|t| t.c).map_err(|e| e.to_string())
    }

    #[test]
    fn whole_numbers_count_steps_and_decimals_are_fractions() {
        assert_eq!(parse("c = 32").unwrap(), Cadence::Steps(32));
        assert_eq!(parse("c = 0.5").unwrap(), Cadence::Fraction(0.5));
        assert_eq!((Cadence::Steps(32).of(2000), Cadence::Fraction(0.5).of(64), Cadence::Fraction(0.625).of(64)), (32, 32, 40));
        assert_eq!((Cadence::Fraction(0.01).of(10), Cadence::Fraction(0.0).of(10), Cadence::Fraction(1.0).of(2000)), (1, 0, 2000));
        assert!(Cadence::Fraction(1.5).validate("finetune.eval_every").unwrap_err().contains("finetune.eval_every = 1.5"));
        assert!(Cadence::Fraction(-1.0).validate("k").is_err() && Cadence::Steps(7).validate("k").is_ok());
        assert!(parse("c = \"50%\"").unwrap_err().contains("a whole number of steps, or a fraction"));
        assert_eq!(toml::to_string(&T { c: Cadence::Fraction(0.75) }).unwrap().trim(), "c = 0.75");
    }
}
