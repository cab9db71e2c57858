//! What changed between the configuration a checkpoint was written under and the one a
//! `--resume` runs with: a changed network is refused (its weights belong to another model),
//! anything else (steps, learning rate, data, losses) is allowed but named, so a resumed run
//! never differs from its first part silently.

use smf_core::{Error, Result};
use std::collections::BTreeMap;

/// Keys whose change makes the checkpoint another network's.
const MODEL_KEYS: &[&str] = &["model", "maxdisp"];
/// Keys that do not change what the run computes.
const IGNORED_KEYS: &[&str] = &["out_dir"];

/// One changed key, as `key: old -> new` (`(unset)` for a missing side).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Change {
    /// Dotted TOML key (`pretrain.schedule.lr`).
    pub key: String,
    /// The checkpoint's value.
    pub old: String,
    /// The value this run uses.
    pub new: String,
}

impl std::fmt::Display for Change {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {} -> {}", self.key, self.old, self.new)
    }
}

/// The keys that differ between `old` (the config `source` was written under) and `new` (this
/// run's), both TOML, the run folder aside.
pub fn changes(source: &str, old: &str, new: &str) -> Result<Vec<Change>> {
    let parse = |text: &str, what: &str| text.parse::<toml::Table>().map_err(|e| Error::invalid(source.to_string(), format!("{what} config does not parse: {e}")));
    let (old, new) = (flatten(&parse(old, "the earlier run's")?), flatten(&parse(new, "this run's")?));
    let unset = || "(unset)".to_string();
    Ok(old
        .keys()
        .chain(new.keys())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .filter(|k| old.get(*k) != new.get(*k) && !IGNORED_KEYS.contains(&k.as_str()))
        .map(|k| Change { key: k.clone(), old: old.get(k).cloned().unwrap_or_else(unset), new: new.get(k).cloned().unwrap_or_else(unset) })
        .collect())
}

/// [`changes`] from a checkpoint's run config (`old`) to this run's (`new`); an error when the
/// model differs, naming `checkpoint` and the change.
pub fn resume_changes(checkpoint: &str, old: &str, new: &str) -> Result<Vec<Change>> {
    let changes = changes(checkpoint, old, new)?;
    let model: Vec<String> = changes.iter().filter(|c| MODEL_KEYS.contains(&c.key.as_str())).map(Change::to_string).collect();
    if !model.is_empty() {
        return Err(Error::invalid(
            checkpoint.to_string(),
            format!("cannot resume: the network changed since this checkpoint ({}); resume with the original config or start a new --out-dir", model.join("; ")),
        ));
    }
    Ok(changes)
}

/// Dotted key -> the value's TOML text, for every leaf (arrays are leaves).
fn flatten(table: &toml::Table) -> BTreeMap<String, String> {
    fn walk(prefix: &str, table: &toml::Table, out: &mut BTreeMap<String, String>) {
        for (k, v) in table {
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match v {
                toml::Value::Table(t) => walk(&key, t, out),
                v => {
                    out.insert(key, v.to_string());
                }
            }
        }
    }
    let mut out = BTreeMap::new();
    walk("", table, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const OLD: &str = "model = \"tiny\"\nout_dir = \"a\"\n[pretrain]\nsteps = 800\nschedule = { lr = 1e-3, milestones = [[700, 2e-4]] }\n";

    #[test]
    fn schedule_changes_are_named_and_the_run_folder_is_not_a_change() {
        let new = OLD.replace("800", "2000").replace("[[700, 2e-4]]", "[[700, 2e-4], [1700, 5e-5]]").replace("\"a\"", "\"b\"");
        let changes = resume_changes("ck.safetensors", OLD, &new).unwrap();
        let shown: Vec<String> = changes.iter().map(Change::to_string).collect();
        assert_eq!(shown, ["pretrain.schedule.milestones: [[700, 0.0002]] -> [[700, 0.0002], [1700, 0.00005]]", "pretrain.steps: 800 -> 2000"]);
        assert!(resume_changes("ck", OLD, OLD).unwrap().is_empty());
    }

    #[test]
    fn a_model_change_is_refused_naming_the_checkpoint_and_both_models() {
        let err = resume_changes("ck.safetensors", OLD, &OLD.replace("tiny", "dinov2_vit_s")).unwrap_err().to_string();
        assert!(err.contains("ck.safetensors") && err.contains("model: \"tiny\" -> \"dinov2_vit_s\""), "{err}");
        let err = resume_changes("ck", OLD, &format!("maxdisp = 96\n{OLD}")).unwrap_err().to_string();
        assert!(err.contains("maxdisp: (unset) -> 96"), "{err}");
    }
}
