//! Running the PyTorch reference scripts in the repository's `.venv` (created by
//! `cargo xtask setup`). Parity tests and `cargo xtask parity` / `bench` use this.
//!
//! A binary copied to another machine (the device pack of `cargo xtask device-pack`) has no
//! checkout beside it: there `SMF_PYTHON` names the interpreter (one with torch) and
//! `SMF_SCRIPTS_DIR` the folder holding the scripts.

use crate::{Error, Result};
use std::ffi::OsString;
use std::path::PathBuf;
use std::process::Command;

/// Environment variable naming the python interpreter to use instead of the venv's.
pub const PYTHON_ENV: &str = "SMF_PYTHON";
/// Environment variable naming the folder of the reference scripts instead of `scripts/`.
pub const SCRIPTS_ENV: &str = "SMF_SCRIPTS_DIR";

fn non_empty(v: Option<OsString>) -> Option<PathBuf> {
    v.filter(|s| !s.is_empty()).map(PathBuf::from)
}

/// The python interpreter: `SMF_PYTHON` when set, else the venv's.
pub fn python() -> PathBuf {
    python_from(std::env::var_os(PYTHON_ENV))
}

/// [`python`] for a given value of `SMF_PYTHON`.
pub fn python_from(var: Option<OsString>) -> PathBuf {
    non_empty(var).unwrap_or_else(|| crate::workspace_root().join(".venv/bin/python"))
}

/// A script under `SMF_SCRIPTS_DIR` when set, else under the repository's `scripts/` folder.
pub fn script(name: &str) -> PathBuf {
    script_from(std::env::var_os(SCRIPTS_ENV), name)
}

/// [`script`] for a given value of `SMF_SCRIPTS_DIR`.
pub fn script_from(var: Option<OsString>, name: &str) -> PathBuf {
    non_empty(var).unwrap_or_else(|| crate::workspace_root().join("scripts")).join(name)
}

/// Why the interpreter of [`python`] cannot be used, naming the way to fix it.
pub fn missing_python(py: &std::path::Path) -> Error {
    let fix = if std::env::var_os(PYTHON_ENV).is_some() {
        format!("{PYTHON_ENV} names no file")
    } else {
        format!("the .venv is missing: run `cargo xtask setup` (or set {PYTHON_ENV} to a python with torch)")
    };
    Error::invalid(py.display().to_string(), fix)
}

/// Run `scripts/<name>` with `args` in the venv; its stdout on success, stderr in the error.
pub fn run_script(name: &str, args: &[&str]) -> Result<String> {
    let py = python();
    if !py.exists() {
        return Err(missing_python(&py));
    }
    let out = Command::new(&py).arg(script(name)).args(args).output().map_err(|e| Error::io(&py, e))?;
    if !out.status.success() {
        return Err(Error::invalid(format!("scripts/{name}"), String::from_utf8_lossy(&out.stderr).into_owned()));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_win_and_empty_values_fall_back_to_the_checkout() {
        assert_eq!(python_from(Some("/opt/torch/.venv/bin/python3".into())), PathBuf::from("/opt/torch/.venv/bin/python3"));
        assert_eq!(python_from(Some("".into())), crate::workspace_root().join(".venv/bin/python"));
        assert_eq!(python_from(None), crate::workspace_root().join(".venv/bin/python"));
        assert_eq!(script_from(Some("/pack/scripts".into()), "w.py"), PathBuf::from("/pack/scripts/w.py"));
        assert_eq!(script_from(None, "w.py"), crate::workspace_root().join("scripts/w.py"));
    }
}
