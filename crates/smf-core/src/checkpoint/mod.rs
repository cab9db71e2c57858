//! Checkpoints: read `.safetensors` and PyTorch zip `.pth`/`.pt`/`.bin`/`.ckpt` state dicts
//! (flat, or nested under `state_dict` / `model`), rename keys, and load them into a
//! [`tch::nn::VarStore`] with a report of missing, unexpected and mis-shaped keys.

mod pickle;
mod rename;
pub mod report;

pub use pickle::Value;
pub use rename::{KeyFate, RenameRules, RenameRulesConfig};
pub use report::LoadReport;

use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tch::{nn::VarStore, Tensor};

/// Keys under which training scripts commonly nest the state dict, tried in this order.
pub const NESTED_KEYS: [&str; 5] = ["state_dict", "model", "model_state_dict", "module", "net"];

/// A named set of tensors read from one file.
#[derive(Debug)]
pub struct Checkpoint {
    path: PathBuf,
    tensors: BTreeMap<String, Tensor>,
}

/// How [`Checkpoint::load_into`] treats keys that do not line up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoadMode {
    /// Any missing, unexpected or mis-shaped key is an error listing them all.
    Strict,
    /// Load what matches; report the rest (e.g. a pretrained backbone under a new head).
    Partial,
}

impl Checkpoint {
    /// Build from tensors already in memory (`path` names their origin in messages).
    pub fn from_tensors(path: impl Into<PathBuf>, tensors: impl IntoIterator<Item = (String, Tensor)>) -> Self {
        Self { path: path.into(), tensors: tensors.into_iter().collect() }
    }

    /// Read a checkpoint, choosing the reader by extension; a nested state dict is found under
    /// the first of [`NESTED_KEYS`] that holds tensors.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with_key(path, None)
    }

    /// Like [`Checkpoint::open`], but take the state dict nested under `key` (`None`: automatic).
    pub fn open_with_key(path: impl AsRef<Path>, key: Option<&str>) -> Result<Self> {
        let path = path.as_ref();
        if !path.is_file() {
            return Err(Error::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "checkpoint file not found")));
        }
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        let tensors = match ext.as_str() {
            "safetensors" => Tensor::read_safetensors(path)
                .map_err(|e| Error::checkpoint(path, format!("unreadable safetensors: {e}")))?,
            "pth" | "pt" | "bin" | "ckpt" | "tar" => {
                let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
                let root = pickle::read_torch_zip(std::io::BufReader::new(file)).map_err(|m| Error::checkpoint(path, m))?;
                state_dict(root, key).map_err(|m| Error::checkpoint(path, m))?
            }
            _ => {
                return Err(Error::checkpoint(path, format!("unsupported extension {ext:?} (use .safetensors, .pth, .pt, .bin, .ckpt)")))
            }
        };
        Ok(Self::from_tensors(path, tensors))
    }

    /// The file this checkpoint came from.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Number of tensors.
    pub fn len(&self) -> usize {
        self.tensors.len()
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }
    /// The tensor stored under `key`.
    pub fn get(&self, key: &str) -> Option<&Tensor> {
        self.tensors.get(key)
    }
    /// All keys in sorted order.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }
    /// All `(key, tensor)` pairs in key order.
    pub fn tensors(&self) -> &BTreeMap<String, Tensor> {
        &self.tensors
    }
    /// Insert or replace a tensor.
    pub fn insert(&mut self, key: impl Into<String>, t: Tensor) {
        self.tensors.insert(key.into(), t);
    }

    /// Apply renaming rules; returns `(old, new)` for renamed keys and the dropped keys.
    pub fn apply(&mut self, rules: &RenameRules) -> Result<(Vec<(String, String)>, Vec<String>)> {
        let mut out = BTreeMap::new();
        let (mut renamed, mut dropped) = (Vec::new(), Vec::new());
        for (k, t) in std::mem::take(&mut self.tensors) {
            match rules.apply(&k) {
                KeyFate::Drop => dropped.push(k),
                KeyFate::Keep(n) => {
                    if out.contains_key(&n) {
                        return Err(Error::checkpoint(&self.path, format!("renaming maps two keys onto {n:?} (last: {k:?})")));
                    }
                    if n != k {
                        renamed.push((k, n.clone()));
                    }
                    out.insert(n, t);
                }
            }
        }
        self.tensors = out;
        Ok((renamed, dropped))
    }

    /// Copy the checkpoint into `vs` (keeping each variable's dtype and device) and report.
    pub fn load_into(&self, vs: &VarStore, mode: LoadMode) -> Result<LoadReport> {
        if mode == LoadMode::Strict {
            self.load_into_except(vs, |_| false)
        } else {
            self.load_into_unchecked(vs)
        }
    }

    /// A strict load in which the variables `may_be_missing` accepts can be absent from the file
    /// (they keep their values, e.g. a frozen backbone loaded from its own cached weights); any
    /// other missing, unexpected or mis-shaped key is an error and nothing is written.
    pub fn load_into_except(&self, vs: &VarStore, may_be_missing: impl Fn(&str) -> bool) -> Result<LoadReport> {
        let mut report = self.report(vs);
        let missing = std::mem::take(&mut report.missing);
        let (_, really): (Vec<String>, Vec<String>) = missing.into_iter().partition(|k| may_be_missing(k));
        report.missing = really;
        if !report.is_clean() {
            return Err(Error::CheckpointMismatch { path: self.path.clone(), report });
        }
        let loaded = self.load_into_unchecked(vs)?.loaded;
        Ok(LoadReport { loaded, ..report })
    }

    fn report(&self, vs: &VarStore) -> LoadReport {
        let vars = vs.variables();
        let mut report = LoadReport::default();
        for (name, var) in &vars {
            match self.tensors.get(name) {
                None => report.missing.push(name.clone()),
                Some(src) if src.size() != var.size() => report.mismatched.push((name.clone(), var.size(), src.size())),
                Some(_) => {}
            }
        }
        report.unexpected = self.tensors.keys().filter(|k| !vars.contains_key(*k)).cloned().collect();
        report.missing.sort();
        report.mismatched.sort();
        report
    }

    /// Copy every tensor whose name and shape match a variable; report the rest.
    fn load_into_unchecked(&self, vs: &VarStore) -> Result<LoadReport> {
        let mut report = self.report(vs);
        let vars = vs.variables();
        let pending: Vec<(&Tensor, &Tensor)> = vars
            .iter()
            .filter_map(|(name, var)| self.tensors.get(name).filter(|src| src.size() == var.size()).map(|src| (var, src)))
            .collect();
        // `copy_` would silently turn integer or boolean tensors into floats: refuse them, and
        // non-finite weights (they make every prediction NaN or Inf), naming each key
        let mut bad = Vec::new();
        for (name, var) in &vars {
            let Some(src) = self.tensors.get(name).filter(|s| s.size() == var.size()) else { continue };
            if is_float(var.kind()) && !is_float(src.kind()) {
                bad.push(format!("{name}: dtype {:?} (a {:?} weight needs a floating-point tensor)", src.kind(), var.kind()));
            } else if is_float(src.kind()) && !all_finite(src)? {
                bad.push(format!("{name}: holds NaN or Inf"));
            }
        }
        if !bad.is_empty() {
            let shown = bad.iter().take(10).cloned().collect::<Vec<_>>().join("
  ");
            let more = if bad.len() > 10 { format!("
  ... and {} more", bad.len() - 10) } else { String::new() };
            return Err(Error::checkpoint(&self.path, format!("{} tensor(s) cannot be loaded:
  {shown}{more}", bad.len())));
        }
        tch::no_grad(|| -> Result<()> {
            for (var, src) in &pending {
                let mut var = (*var).shallow_clone();
                var.f_copy_(src)?;
            }
            Ok(())
        })?;
        report.loaded = pending.len();
        Ok(report)
    }

    /// Refuse a checkpoint any of whose floating-point tensors holds NaN or Inf (naming them).
    pub fn check_finite(&self) -> Result<()> {
        let bad = non_finite_keys(self.tensors.iter().map(|(k, t)| (k.as_str(), t)))?;
        if bad.is_empty() {
            return Ok(());
        }
        let shown: Vec<&str> = bad.iter().take(10).map(String::as_str).collect();
        let more = if bad.len() > shown.len() { ", ..." } else { "" };
        Err(Error::checkpoint(&self.path, format!("{} tensor(s) hold NaN or Inf: {}{more}", bad.len(), shown.join(", "))))
    }

    /// Write all tensors to `.safetensors`, atomically (temp file, fsync, rename).
    pub fn save_safetensors(&self, path: impl AsRef<Path>) -> Result<()> {
        save_safetensors(self.tensors.iter().map(|(k, t)| (k.as_str(), t)), path)
    }
}

/// Write named tensors to a `.safetensors` file atomically.
pub fn save_safetensors<'a>(tensors: impl IntoIterator<Item = (&'a str, &'a Tensor)>, path: impl AsRef<Path>) -> Result<()> {
    let path = path.as_ref();
    let list: Vec<(&str, Tensor)> = tensors.into_iter().map(|(k, t)| (k, t.to_device(tch::Device::Cpu).contiguous())).collect();
    crate::fs::atomic_write_with(path, |tmp| {
        Tensor::write_safetensors(&list, tmp).map_err(|e| Error::checkpoint(path, format!("cannot write: {}", crate::error::torch_text(&e))))
    })
}

/// True for the floating-point dtypes.
pub fn is_float(kind: tch::Kind) -> bool {
    use tch::Kind::*;
    matches!(kind, Half | Float | Double | BFloat16 | Float8e5m2 | Float8e4m3fn | Float8e5m2fnuz | Float8e4m3fnuz)
}

fn all_finite(t: &Tensor) -> Result<bool> {
    if t.numel() == 0 {
        return Ok(true);
    }
    Ok(t.f_isfinite()?.f_all()?.f_int64_value(&[])? == 1)
}

/// The keys of the floating-point tensors among `tensors` that hold NaN or Inf.
pub fn non_finite_keys<'a>(tensors: impl IntoIterator<Item = (&'a str, &'a Tensor)>) -> Result<Vec<String>> {
    let mut bad = Vec::new();
    for (k, t) in tensors {
        if is_float(t.kind()) && !all_finite(t)? {
            bad.push(k.to_string());
        }
    }
    Ok(bad)
}

/// Pick the state dict out of the unpickled object.
fn state_dict(root: Value, key: Option<&str>) -> std::result::Result<Vec<(String, Tensor)>, String> {
    let Value::Dict(entries) = root else { return Err("the file does not hold a dict".into()) };
    let all_tensors = entries.iter().all(|(_, v)| matches!(v, Value::Tensor(_)));
    if key.is_none() && all_tensors {
        return tensor_entries(entries);
    }
    let keys: Vec<String> = entries.iter().filter_map(|(k, _)| k.as_str().map(str::to_string)).collect();
    let mut entries = entries;
    for want in wanted_keys(key) {
        if let Some(i) = entries.iter().position(|(k, v)| k.as_str() == Some(want) && matches!(v, Value::Dict(_))) {
            let (_, Value::Dict(inner)) = entries.swap_remove(i) else { unreachable!() };
            if inner.iter().any(|(_, v)| matches!(v, Value::Tensor(_))) {
                // a non-tensor entry would otherwise be reported as "missing" at load time
                let odd: Vec<String> = inner
                    .iter()
                    .filter(|(_, v)| !matches!(v, Value::Tensor(_)))
                    .map(|(k, v)| format!("{}: {}", k.as_str().unwrap_or("<non-string key>"), kind_name(v)))
                    .collect();
                if !odd.is_empty() {
                    let shown = odd.iter().take(8).cloned().collect::<Vec<_>>().join(", ");
                    return Err(format!("the state dict under {want:?} has {} entries that are not tensors ({shown})", odd.len()));
                }
                return tensor_entries(inner);
            }
        }
    }
    let tensorless: Vec<&str> = keys.iter().map(String::as_str).filter(|k| wanted_keys(key).contains(k)).collect();
    let found = if tensorless.is_empty() { String::new() } else { format!("; {} hold(s) no tensors", tensorless.join(", ")) };
    Err(format!(
        "no state dict of tensors found (top-level keys: {}{found}); name the entry that holds it with `smf convert --state-dict-key KEY` \
         (Checkpoint::open_with_key in the library)",
        keys.join(", ")
    ))
}

/// The keys a nested state dict is looked for under: `key`, else [`NESTED_KEYS`].
fn wanted_keys(key: Option<&str>) -> Vec<&str> {
    key.map_or_else(|| NESTED_KEYS.to_vec(), |k| vec![k])
}

/// What a non-tensor pickle value is, for messages.
fn kind_name(v: &Value) -> String {
    match v {
        Value::None => "None".into(),
        Value::Bool(_) => "a bool".into(),
        Value::Int(_) => "an int".into(),
        Value::Float(_) => "a float".into(),
        Value::Str(_) => "a str".into(),
        Value::Bytes(_) => "bytes".into(),
        Value::Tuple(_) => "a tuple".into(),
        Value::List(_) => "a list".into(),
        Value::Dict(_) => "a dict".into(),
        Value::Global(m, n) => format!("{m}.{n}"),
        Value::Storage(..) => "a storage".into(),
        Value::Tensor(_) => "a tensor".into(),
        Value::Object(o) => format!("an object built by {o}"),
    }
}

fn tensor_entries(entries: Vec<(Value, Value)>) -> std::result::Result<Vec<(String, Tensor)>, String> {
    entries
        .into_iter()
        .map(|(k, v)| match (k, v) {
            (Value::Str(k), Value::Tensor(t)) => Ok((k, t)),
            (Value::Str(k), v) => Err(format!("state dict entry {k:?} holds {}, not a tensor", kind_name(&v))),
            (k, _) => Err(format!("state dict key {} is not a string", kind_name(&k))),
        })
        .collect()
}
