//! The PyTorch side: `scripts/bench_worker.py` started once in the repository's `.venv` (or the
//! interpreter and script folder named by `SMF_PYTHON` / `SMF_SCRIPTS_DIR`, see smf-core's `reference`) and kept
//! alive, one JSON command per line on its stdin, one JSON answer per line on its stdout, so that
//! interpreter start-up, imports and model building are never timed (the worker times its forward).

use serde_json::{json, Value};
use smf_core::{reference, Error, Result};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

const SCRIPT: &str = "bench_worker.py";

/// A running worker process.
#[derive(Debug)]
pub struct TorchWorker {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

/// One timed forward of the reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorchRun {
    /// Wall time of the forward (synchronised on CUDA), ms.
    pub ms: f64,
    /// The worker's peak RSS during that forward, MiB.
    pub peak_rss_mb: Option<f64>,
}

fn worker_error(message: impl Into<String>) -> Error {
    Error::invalid(format!("scripts/{SCRIPT}"), message)
}

impl TorchWorker {
    /// Start the worker in the `.venv` (its stderr goes to ours).
    pub fn start() -> Result<Self> {
        let py = reference::python();
        if !py.exists() {
            return Err(reference::missing_python(&py));
        }
        let mut child = Command::new(&py)
            .arg(reference::script(SCRIPT))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| Error::io(&py, e))?;
        let stdin = child.stdin.take().ok_or_else(|| worker_error("no stdin pipe"))?;
        let stdout = BufReader::new(child.stdout.take().ok_or_else(|| worker_error("no stdout pipe"))?);
        Ok(Self { child, stdin, stdout })
    }

    /// Send one command and read its answer; an `error` answer becomes an error naming `what`.
    pub fn request(&mut self, what: &str, msg: &Value) -> Result<Value> {
        writeln!(self.stdin, "{msg}").and_then(|_| self.stdin.flush()).map_err(|e| worker_error(format!("{what}: cannot write: {e}")))?;
        let mut line = String::new();
        let n = self.stdout.read_line(&mut line).map_err(|e| worker_error(format!("{what}: cannot read: {e}")))?;
        if n == 0 {
            return Err(worker_error(format!("{what}: the worker exited (see its stderr above)")));
        }
        let reply: Value = serde_json::from_str(&line).map_err(|e| worker_error(format!("{what}: bad answer {line:?}: {e}")))?;
        match reply.get("error").and_then(Value::as_str) {
            Some(err) => Err(worker_error(format!("{what}: {err}"))),
            None => Ok(reply),
        }
    }

    /// Build reference case `kind` with `params`, writing weights, inputs and its outputs into `dir`.
    /// Returns the worker's `info` (torch version, threads, dtype, ...).
    pub fn setup(&mut self, kind: &str, params: &Value, dir: &Path, opts: &crate::BenchOptions) -> Result<Value> {
        let msg = json!({
            "cmd": "setup", "case": kind, "dir": dir, "params": params, "threads": opts.threads,
            "device": if opts.device.is_cuda() { "cuda" } else { "cpu" }, "tf32": opts.tf32, "bf16": opts.bf16,
        });
        Ok(self.request(&format!("setup {kind}"), &msg)?.get("info").cloned().unwrap_or(Value::Null))
    }

    /// One timed forward of the case set up last.
    pub fn run(&mut self, what: &str) -> Result<TorchRun> {
        let reply = self.request(what, &json!({"cmd": "run"}))?;
        let ms = reply.get("ms").and_then(Value::as_f64).ok_or_else(|| worker_error(format!("{what}: no `ms` in {reply}")))?;
        Ok(TorchRun { ms, peak_rss_mb: reply.get("peak_rss_mb").and_then(Value::as_f64) })
    }
}

impl Drop for TorchWorker {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "{}", json!({"cmd": "quit"}));
        let _ = self.stdin.flush();
        let _ = self.child.wait();
    }
}
