//! What loading a checkpoint into a `VarStore` did: the loaded count and the keys that did not
//! line up (the report [`crate::Error::CheckpointMismatch`] carries).

use std::fmt;

/// What a load did: loaded count and the keys that did not line up.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoadReport {
    /// Variables loaded from the file.
    pub loaded: usize,
    /// Model variables absent from the file.
    pub missing: Vec<String>,
    /// File keys (after renaming) the model has no variable for.
    pub unexpected: Vec<String>,
    /// `(key, model shape, file shape)` for keys present on both sides with different shapes.
    pub mismatched: Vec<(String, Vec<i64>, Vec<i64>)>,
}

impl LoadReport {
    /// True when every key lined up.
    pub fn is_clean(&self) -> bool {
        self.missing.is_empty() && self.unexpected.is_empty() && self.mismatched.is_empty()
    }
}

impl fmt::Display for LoadReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "  loaded {} tensors", self.loaded)?;
        let list = |f: &mut fmt::Formatter<'_>, title: &str, keys: &[String]| -> fmt::Result {
            if !keys.is_empty() {
                writeln!(f, "  {title} ({}): {}", keys.len(), keys.join(", "))?;
            }
            Ok(())
        };
        list(f, "missing from the file", &self.missing)?;
        list(f, "unexpected in the file", &self.unexpected)?;
        for (k, m, c) in &self.mismatched {
            writeln!(f, "  shape mismatch {k}: model {m:?}, file {c:?}")?;
        }
        Ok(())
    }
}
