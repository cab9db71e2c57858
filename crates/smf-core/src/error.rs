//! The error type shared by every smf library crate: each variant names the file, key or shape at fault.

use std::path::PathBuf;

/// Result alias used across smf crates.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in smf library code.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file at fault.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A config file (or string) did not parse: unknown key, wrong type, bad syntax.
    #[error("config {}: {message}", path.display())]
    Config {
        /// Where the config came from (a file, or `<string>`).
        path: PathBuf,
        /// The parser's message, naming the key and its line.
        message: String,
    },
    /// A checkpoint file is malformed or of an unsupported layout.
    #[error("checkpoint {}: {message}", path.display())]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A checkpoint does not fit the model: the keys that are missing, unexpected or mis-shaped.
    #[error("checkpoint {} does not fit the model:\n{report}", path.display())]
    CheckpointMismatch {
        /// The checkpoint file.
        path: PathBuf,
        /// The full report (see [`crate::checkpoint::report::LoadReport`]).
        report: crate::checkpoint::report::LoadReport,
    },
    /// A tensor had the wrong shape.
    #[error("{what}: expected shape {expected}, got {got:?}")]
    Shape {
        /// The tensor (or argument) at fault.
        what: String,
        /// A description of the expected shape.
        expected: String,
        /// The shape that was given.
        got: Vec<i64>,
    },
    /// A device that was asked for cannot be used.
    #[error("device {spec:?}: {message}")]
    Device {
        /// The requested device string.
        spec: String,
        /// Why it cannot be used.
        message: String,
    },
    /// An argument or input value is invalid (non-finite values, bad parameter, ...).
    #[error("{what}: {message}")]
    Invalid {
        /// The input at fault (a file, an argument name).
        what: String,
        /// What is wrong with it.
        message: String,
    },
    /// An error raised inside libtorch (shown without its C++ stack trace: [`without_cpp_trace`]).
    #[error("libtorch: {}", torch_text(.0))]
    Torch(#[from] tch::TchError),
}

/// A libtorch error as text, without its C++ stack trace: what every conversion of a
/// [`tch::TchError`] into a message uses.
pub fn torch_text(e: &tch::TchError) -> String {
    without_cpp_trace(&e.to_string()).into_owned()
}

/// Whether the environment asks for C++ stack traces: `TORCH_SHOW_CPP_STACKTRACES` or
/// `RUST_BACKTRACE` set to anything but `0`.
fn cpp_traces_wanted() -> bool {
    ["TORCH_SHOW_CPP_STACKTRACES", "RUST_BACKTRACE"].iter().any(|v| std::env::var_os(v).is_some_and(|x| x != "0"))
}

/// A libtorch message without the C++ stack trace libtorch appends to it (`Exception raised
/// from …` and the `frame #N: …` lines), unless [`cpp_traces_wanted`].
pub fn without_cpp_trace(msg: &str) -> std::borrow::Cow<'_, str> {
    if cpp_traces_wanted() {
        msg.into()
    } else {
        cut_cpp_trace(msg)
    }
}

/// `msg` up to libtorch's `Exception raised from`, without `frame #N:` lines.
fn cut_cpp_trace(msg: &str) -> std::borrow::Cow<'_, str> {
    let is_trace = |l: &str| l.trim_start().starts_with("frame #");
    let start = "Exception raised from";
    if !(msg.contains(start) || msg.lines().any(is_trace)) {
        return msg.into();
    }
    let head = msg.find(start).map_or(msg, |i| &msg[..i]);
    let kept: Vec<&str> = head.lines().filter(|l| !is_trace(l)).collect();
    kept.join("\n").trim_end().to_string().into()
}

impl Error {
    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }

    /// An [`Error::Checkpoint`] for `path`.
    pub fn checkpoint(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Checkpoint { path: path.into(), message: message.into() }
    }

    /// An [`Error::Invalid`] naming `what`.
    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid { what: what.into(), message: message.into() }
    }

    /// An [`Error::Shape`] for the tensor `what`.
    pub fn shape(what: impl Into<String>, expected: impl Into<String>, got: Vec<i64>) -> Self {
        Self::Shape { what: what.into(), expected: expected.into(), got }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpp_stack_trace_is_cut_from_libtorch_messages() {
        let msg = "Parent directory ro does not exist.\nException raised from save at torch/csrc/jit/serialization/export.cpp:12 (most recent call first):\nframe #0: c10::Error::Error() + 0x9b (0x7f in libc10.so)\nframe #1: at::save() + 0x2";
        assert_eq!(cut_cpp_trace(msg), "Parent directory ro does not exist.");
        let enforce = "[enforce fail at alloc_cpu.cpp:127] can't allocate memory\nframe #0: c10::ThrowEnforceNotMet() + 0x6a (0x7f in libc10.so)";
        assert_eq!(cut_cpp_trace(enforce), "[enforce fail at alloc_cpu.cpp:127] can't allocate memory");
        assert_eq!(cut_cpp_trace("no trace here\nsecond line"), "no trace here\nsecond line");
        // the environment decides for the messages themselves (the `smf` tests run without it)
        let e = Error::from(tch::TchError::Torch(msg.to_string())).to_string();
        assert_eq!(e.contains("frame #"), cpp_traces_wanted(), "{e}");
    }
}
