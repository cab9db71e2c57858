//! The rule every command follows before it writes anything: no output is one of its inputs
//! (under any spelling: relative, absolute, through a symlink or `..`), and no two outputs are
//! the same file.

use anyhow::{bail, Result};
use smf_data::Dataset;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub use smf_core::fs::same_file_key;

/// Refuse `outputs` (the flag asking for each, and its file) when one of them is one of
/// `inputs` (what each is, and its file) or two of them are the same file.
pub fn check_distinct(inputs: &[(String, PathBuf)], outputs: &[(String, PathBuf)]) -> Result<()> {
    let inputs: HashMap<PathBuf, &(String, PathBuf)> = inputs.iter().map(|i| (same_file_key(&i.1), i)).collect();
    let mut written: HashMap<PathBuf, &str> = HashMap::new();
    for (flag, p) in outputs {
        let key = same_file_key(p);
        if let Some((what, input)) = inputs.get(&key) {
            bail!("{flag} {}: would overwrite an input, the {what} {}; write the outputs elsewhere", p.display(), input.display());
        }
        if let Some(other) = written.insert(key, flag) {
            bail!("{other} and {flag} would both write {}; give them different files or folders", p.display());
        }
    }
    Ok(())
}

/// The files a run over `ds` reads (each pair's views, ground truth and calibration) and its
/// `--checkpoint`, each named for messages.
pub fn inputs_of(ds: &dyn Dataset, checkpoint: Option<&Path>) -> Vec<(String, PathBuf)> {
    let mut inputs: Vec<(String, PathBuf)> = (0..ds.len()).filter_map(|i| ds.files(i)).flat_map(|s| s.inputs()).map(|(what, p)| (what.to_string(), p)).collect();
    inputs.extend(checkpoint.map(|p| ("--checkpoint".to_string(), p.to_path_buf())));
    inputs
}
