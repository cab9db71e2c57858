//! Metrics to JSONL: one JSON object per line (`{"stage":..,"step":..,"loss":..,...}`),
//! flushed per line so a killed run keeps everything it logged.

use smf_core::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// An append-only JSONL metrics file.
#[derive(Debug)]
pub struct MetricsLog {
    path: PathBuf,
    file: std::fs::File,
}

impl MetricsLog {
    /// Open `path` for appending (created with its folder if needed).
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let file = std::fs::OpenOptions::new().create(true).append(true).open(&path).map_err(|e| Error::io(&path, e))?;
        Ok(Self { path, file })
    }

    /// Append one record.
    pub fn write(&mut self, record: &serde_json::Value) -> Result<()> {
        let mut line = record.to_string();
        line.push('\n');
        self.file.write_all(line.as_bytes()).and_then(|()| self.file.flush()).map_err(|e| Error::io(&self.path, e))
    }

    /// Keep only the records for which `keep` is true (rewritten atomically, then appended to
    /// again): a resumed run drops what its first part logged after the checkpoint it resumes
    /// from, so replayed steps are not logged twice. Returns how many records were dropped.
    pub fn retain(&mut self, keep: impl Fn(&serde_json::Value) -> bool) -> Result<usize> {
        let text = std::fs::read_to_string(&self.path).map_err(|e| Error::io(&self.path, e))?;
        // a line cut short by a kill is not a record: it goes too
        let kept: Vec<&str> = text.lines().filter(|l| serde_json::from_str(l).is_ok_and(|v| keep(&v))).collect();
        let dropped = text.lines().count() - kept.len();
        if dropped == 0 {
            return Ok(0);
        }
        let mut body = kept.join("\n");
        if !body.is_empty() {
            body.push('\n');
        }
        smf_core::fs::atomic_write(&self.path, body.as_bytes())?;
        *self = Self::open(&self.path)?;
        Ok(dropped)
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Read every record of a JSONL file (malformed lines are an error naming the line).
pub fn read_jsonl(path: impl AsRef<Path>) -> Result<Vec<serde_json::Value>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| serde_json::from_str(l).map_err(|e| Error::invalid(format!("{}:{}", path.display(), i + 1), e.to_string())))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn appends_and_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m/metrics.jsonl");
        let mut log = MetricsLog::open(&p).unwrap();
        log.write(&serde_json::json!({"step": 1, "loss": 0.5})).unwrap();
        drop(log);
        MetricsLog::open(&p).unwrap().write(&serde_json::json!({"step": 2, "loss": 0.25})).unwrap();
        let recs = read_jsonl(&p).unwrap();
        assert_eq!(recs.len(), 2);
        assert_eq!(recs[1]["loss"], 0.25);
        std::fs::write(&p, "{\"a\":1}\nnot json\n").unwrap();
        assert!(read_jsonl(&p).unwrap_err().to_string().contains("metrics.jsonl:2"));
    }

    #[test]
    fn retain_drops_records_and_a_torn_last_line_and_keeps_appending() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("metrics.jsonl");
        std::fs::write(&p, "{\"step\":1}\n{\"step\":2}\n{\"step\":3}\n{\"ste").unwrap();
        let mut log = MetricsLog::open(&p).unwrap();
        assert_eq!(log.retain(|r| r["step"].as_u64().is_some_and(|s| s <= 2)).unwrap(), 2);
        log.write(&serde_json::json!({"step": 3})).unwrap();
        let steps: Vec<u64> = read_jsonl(&p).unwrap().iter().map(|r| r["step"].as_u64().unwrap()).collect();
        assert_eq!(steps, [1, 2, 3]);
        assert_eq!(log.retain(|_| true).unwrap(), 0);
    }
}
