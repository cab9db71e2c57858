//! Reading a training config file: the file it builds on (`extends`, stated in the file, never
//! implied), its relative paths resolved against the folder of the file that names them, and
//! which file set each path (for the errors that name a missing one). A file that extends another
//! never inherits its run folder (it gets `runs/<its stem>` beside it unless it names one), and a
//! switch a file turns off drops the keys it inherited for that switch ([`SWITCHES`]).

use smf_core::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};

/// The main job (`configs/train/default.toml`), embedded so that `extends = "default"` works from
/// any folder; its relative paths resolve against that file's folder in the repository.
const DEFAULT_TOML: &str = include_str!("../../../configs/train/default.toml");
/// The `extends` value naming the embedded main job (any other value is a path).
pub const DEFAULT_NAME: &str = "default";
/// The most files one `extends` chain may hold.
const MAX_CHAIN: usize = 16;
/// Path-valued keys at the top of a training config.
const TOP_PATHS: [&str; 2] = ["out_dir", "init"];
/// Path-valued keys of a dataset table (`[<section>.data]` and each of its `parts`).
const DATA_PATHS: [&str; 2] = ["root", "textures"];
/// The sections that hold a dataset table.
const DATA_SECTIONS: [&str; 3] = ["pretrain", "finetune", "eval"];
/// `(section, key, value that turns it off, the keys that only mean something with it on)`: a
/// file setting `section.key` to that value drops what it inherits of those keys, so every
/// `extends` chain can turn off what it inherits (the keys it sets itself stay, and are checked).
const SWITCHES: [(&str, &str, SwitchOff, &[&str]); 2] = [
    ("eval", "fill_occlusions", SwitchOff::False, &["fill_with", "arbitrate"]),
    ("eval", "fill_with", SwitchOff::Empty, &["arbitrate"]),
];

/// The value that turns a [`SWITCHES`] key off.
#[derive(Clone, Copy)]
enum SwitchOff {
    False,
    Empty,
}

impl SwitchOff {
    fn matches(self, v: &toml::Value) -> bool {
        match self {
            Self::False => v.as_bool() == Some(false),
            Self::Empty => v.as_str() == Some(""),
        }
    }
}

/// Which file set each path-valued key (dotted key, e.g. `finetune.data.root`).
#[derive(Debug, Clone, Default)]
pub struct PathOrigins(pub BTreeMap<String, PathBuf>);

/// Provenance, not configuration: two configs with the same values are equal wherever their
/// paths were written.
impl PartialEq for PathOrigins {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// A file with the files it extends merged under it, paths resolved.
pub(crate) struct Layered {
    /// The merged TOML.
    pub value: toml::Value,
    /// Which file set each path.
    pub origins: PathOrigins,
}

/// Where the embedded main job lives in the repository.
pub fn default_path() -> PathBuf {
    smf_core::workspace_root().join("configs/train/default.toml")
}

/// The embedded main job.
pub(crate) fn embedded_default() -> Result<Layered> {
    layer(DEFAULT_TOML, &default_path(), &mut Vec::new())
}

/// The file at `path`, with what it extends under it.
pub(crate) fn read(path: &Path) -> Result<Layered> {
    read_chain(&absolute(path), &mut Vec::new())
}

fn read_chain(path: &Path, chain: &mut Vec<PathBuf>) -> Result<Layered> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    layer(&text, path, chain)
}

fn config_error(origin: &Path, message: impl Into<String>) -> Error {
    Error::Config { path: origin.to_path_buf(), message: message.into() }
}

/// Parse `text` (read from `origin`), resolve its paths and merge it over what it extends.
fn layer(text: &str, origin: &Path, chain: &mut Vec<PathBuf>) -> Result<Layered> {
    if chain.iter().any(|p| p == origin) || chain.len() >= MAX_CHAIN {
        let names: Vec<String> = chain.iter().chain([&origin.to_path_buf()]).map(|p| p.display().to_string()).collect();
        return Err(config_error(origin, format!("`extends` goes round in a cycle: {}", names.join(" -> "))));
    }
    chain.push(origin.to_path_buf());
    let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| config_error(origin, e.to_string().trim_end()))?;
    let dir = origin.parent().map_or_else(|| PathBuf::from("/"), Path::to_path_buf);
    if table.contains_key("extends") && !table.contains_key("out_dir") {
        table.insert("out_dir".into(), own_run_folder(origin).into());
    }
    let mut origins = PathOrigins::default();
    resolve_paths(&mut table, &dir, origin, &mut origins);
    let mut layered = match table.remove("extends") {
        None => Layered { value: toml::Value::Table(toml::Table::new()), origins: PathOrigins::default() },
        Some(toml::Value::String(base)) => base_layer(&base, &dir, origin, chain)?,
        Some(other) => return Err(config_error(origin, format!("extends = {other}: expected a string (\"{DEFAULT_NAME}\" or a path to a .toml file)"))),
    };
    drop_switched_off(&mut layered.value, &table);
    merge(&mut layered.value, toml::Value::Table(table));
    layered.origins.0.extend(origins.0);
    Ok(layered)
}

/// The run folder of a file that extends another and names none: `runs/<file stem>` beside it,
/// never the folder of the run it builds on (that run's checkpoints are someone's work).
fn own_run_folder(origin: &Path) -> String {
    let stem = origin.file_stem().map_or_else(|| "train".into(), |s| s.to_string_lossy().into_owned());
    format!("runs/{stem}")
}

/// Remove from `base` the keys that a [`SWITCHES`] key `over` turns off makes meaningless.
fn drop_switched_off(base: &mut toml::Value, over: &toml::Table) {
    for (section, key, off, dependents) in SWITCHES {
        let turned_off = over.get(section).and_then(|s| s.get(key)).is_some_and(|v| off.matches(v));
        if let (true, Some(toml::Value::Table(inherited))) = (turned_off, base.get_mut(section)) {
            for d in dependents {
                inherited.remove(*d);
            }
        }
    }
}

/// What `extends = "<name>"` in `origin` (in folder `dir`) names.
fn base_layer(name: &str, dir: &Path, origin: &Path, chain: &mut Vec<PathBuf>) -> Result<Layered> {
    if name == DEFAULT_NAME {
        return layer(DEFAULT_TOML, &default_path(), chain);
    }
    let path = normalise(&dir.join(name));
    if !path.is_file() {
        return Err(config_error(origin, format!("extends = {name:?} = {}: no such file", path.display())));
    }
    read_chain(&path, chain)
}

/// Merge `over` into `base`, table by table; a `data` table is replaced whole (its fields depend
/// on its `kind`).
fn merge(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) if slot.is_table() && v.is_table() && k != "data" => merge(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

fn resolve_paths(table: &mut toml::Table, dir: &Path, origin: &Path, origins: &mut PathOrigins) {
    for key in TOP_PATHS {
        resolve(table, key, key.to_string(), dir, origin, origins);
    }
    if table.get("model").and_then(toml::Value::as_str).is_some_and(|m| m.ends_with(".toml")) {
        resolve(table, "model", "model".into(), dir, origin, origins);
    }
    for section in DATA_SECTIONS {
        if let Some(data) = table.get_mut(section).and_then(|s| s.get_mut("data")).and_then(toml::Value::as_table_mut) {
            resolve_data(data, &format!("{section}.data"), dir, origin, origins);
        }
        let replay = table.get_mut(section).and_then(|s| s.get_mut("replay")).and_then(|r| r.get_mut("data"));
        if let Some(data) = replay.and_then(toml::Value::as_table_mut) {
            resolve_data(data, &format!("{section}.replay.data"), dir, origin, origins);
        }
    }
}

fn resolve_data(data: &mut toml::Table, prefix: &str, dir: &Path, origin: &Path, origins: &mut PathOrigins) {
    for key in DATA_PATHS {
        resolve(data, key, format!("{prefix}.{key}"), dir, origin, origins);
    }
    if let Some(toml::Value::Array(parts)) = data.get_mut("parts") {
        for (i, part) in parts.iter_mut().enumerate() {
            if let Some(t) = part.as_table_mut() {
                resolve_data(t, &format!("{prefix}.parts[{i}]"), dir, origin, origins);
            }
        }
    }
}

/// Make `table[key]`, a path string, absolute against `dir`, and record that `origin` set it
/// (`""` stays: it means "none").
fn resolve(table: &mut toml::Table, key: &str, dotted: String, dir: &Path, origin: &Path, origins: &mut PathOrigins) {
    let Some(toml::Value::String(s)) = table.get_mut(key) else { return };
    if s.is_empty() {
        return;
    }
    *s = normalise(&dir.join(s.as_str())).to_string_lossy().into_owned();
    origins.0.insert(dotted, origin.to_path_buf());
}

/// `path` against the working directory when relative.
fn absolute(path: &Path) -> PathBuf {
    normalise(&std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf()))
}

/// `path` with `.` and `a/..` removed (lexically: what a reader of the error expects to see).
pub fn normalise(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.components().next_back(), Some(Component::Normal(_))) => {
                out.pop();
            }
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_resolve_against_the_folder_of_the_file_that_names_them() {
        let dir = tempfile::tempdir().unwrap();
        let (base, sub) = (dir.path().join("base"), dir.path().join("rig/cfg"));
        std::fs::create_dir_all(&base).unwrap();
        std::fs::create_dir_all(&sub).unwrap();
        std::fs::write(base.join("b.toml"), "out_dir = \"runs/b\"\n[eval.data]\nkind = \"folder\"\nroot = \"../val\"\n").unwrap();
        let text = "extends = \"../../base/b.toml\"\ninit = \"\"\n[finetune.data]\nkind = \"concat\"\n[[finetune.data.parts]]\nkind = \"folder\"\nroot = \"./pairs\"\n";
        std::fs::write(sub.join("mine.toml"), text).unwrap();
        let l = read(&sub.join("mine.toml")).unwrap();
        let s = |k: &str| l.value.get(k).unwrap().as_str().unwrap().to_string();
        // its own run folder beside it, never the base's runs/b
        assert_eq!((s("out_dir"), s("init")), (sub.join("runs/mine").display().to_string(), String::new()));
        assert_eq!(read(&base.join("b.toml")).unwrap().value["out_dir"].as_str(), Some(base.join("runs/b").to_str().unwrap()));
        assert_eq!(l.value["eval"]["data"]["root"].as_str(), Some(dir.path().join("val").to_str().unwrap()));
        assert_eq!(l.value["finetune"]["data"]["parts"][0]["root"].as_str(), Some(sub.join("pairs").to_str().unwrap()));
        assert_eq!(l.origins.0["finetune.data.parts[0].root"], sub.join("mine.toml"));
        assert_eq!(l.origins.0["eval.data.root"], base.join("b.toml"));
        assert!(l.value.get("extends").is_none() && !l.origins.0.contains_key("init"));
    }

    #[test]
    fn a_missing_base_and_a_cycle_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.toml");
        std::fs::write(&p, "extends = \"nope.toml\"\n").unwrap();
        let err = read(&p).err().unwrap().to_string();
        assert!(err.contains("a.toml") && err.contains(&dir.path().join("nope.toml").display().to_string()) && err.contains("no such file"), "{err}");
        std::fs::write(&p, "extends = \"b.toml\"\n").unwrap();
        std::fs::write(dir.path().join("b.toml"), "extends = \"a.toml\"\n").unwrap();
        let err = read(&p).err().unwrap().to_string();
        assert!(err.contains("cycle") && err.contains("b.toml"), "{err}");
        std::fs::write(&p, "extends = 3\n").unwrap();
        assert!(read(&p).err().unwrap().to_string().contains("extends = 3"));
    }

    /// A switch turned off drops the inherited keys that depend on it, not the ones the same
    /// file sets.
    #[test]
    fn a_switch_turned_off_drops_what_it_inherited_for_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("off.toml");
        let eval = |text: &str| {
            std::fs::write(&p, format!("extends = \"default\"\n[eval]\n{text}\n")).unwrap();
            read(&p).unwrap().value["eval"].as_table().unwrap().clone()
        };
        let main = eval("");
        assert!(main.contains_key("fill_with") && main["arbitrate"].as_bool() == Some(true), "{main:?}");
        let off = eval("fill_occlusions = false");
        assert!(!off.contains_key("fill_with") && !off.contains_key("arbitrate") && off.contains_key("reference"), "{off:?}");
        let empty = eval("fill_with = \"\"");
        assert!(!empty.contains_key("arbitrate") && empty["fill_occlusions"].as_bool() == Some(true), "{empty:?}");
        let own = eval("fill_occlusions = false\nfill_with = \".x.pfm\"");
        assert_eq!(own["fill_with"].as_str(), Some(".x.pfm"), "a key the file sets itself stays");
    }

    #[test]
    fn the_embedded_main_job_resolves_in_the_repository() {
        let l = embedded_default().unwrap();
        let root = l.value["finetune"]["data"]["root"].as_str().unwrap();
        assert_eq!(Path::new(root), smf_core::workspace_root().join("data/motorcycle"));
        // the main job keeps its own run folder (it extends nothing)
        assert_eq!(Path::new(l.value["out_dir"].as_str().unwrap()), smf_core::workspace_root().join("runs/default"));
        assert_eq!(normalise(Path::new("/a/./b/../c")), Path::new("/a/c"));
    }
}
