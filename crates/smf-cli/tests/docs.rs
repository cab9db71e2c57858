//! The docs say only what the repository and the binary have. README.md, ARCHITECTURE.md,
//! docs/*.md and weights/README.md are read as a user reads them, and this test fails when one
//! of them names:
//!
//! - a repository file that does not exist (a path under one of the checkout's folders, or any
//!   `.md` file);
//! - an `smf` subcommand that `smf --help` does not list, or a crate-layout row of `smf` that
//!   leaves one out;
//! - a network preset other than `smf_stereo::config::PRESETS` (the `--config` help must list them
//!   all, and so must the README), or an evaluation preset `smf eval --preset` lacks;
//! - a config table or key that neither `smf train --print-config` (the main job and the paper's
//!   recipe) nor a config file of `configs/` has, or a value of "the main job's `key = value`"
//!   other than the one `--print-config` prints;
//! - an `SMF_*` environment variable that the code reads and the README does not document;
//! - a work-period label (the word for a work period followed by its number) instead of a date or commit.
//!
//! Every shell block of README.md and docs/rig.md is preceded by `<!-- run: <test file>::<test fn> -->`
//! (a test runs it as written: the file must exist, hold that function and read the doc) or
//! `<!-- example: <reason> -->`; every fenced block says its language.

mod common;

use common::*;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    smf_core::workspace_root()
}

/// The docs a user is pointed to, as (path relative to the root, text).
fn docs() -> Vec<(String, String)> {
    let mut names: Vec<String> = vec!["README.md".into(), "ARCHITECTURE.md".into(), "weights/README.md".into()];
    let mut more: Vec<String> = std::fs::read_dir(root().join("docs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".md"))
        .map(|n| format!("docs/{n}"))
        .collect();
    more.sort();
    names.extend(more);
    names.into_iter().map(|n| (n.clone(), std::fs::read_to_string(root().join(&n)).unwrap())).collect()
}

/// The top-level folders of the checkout a doc may name files in (generated ones — `data/`,
/// `runs/`, `target/`, `.weights/`, `.venv/` — are made by the commands and not checked).
const TRACKED_DIRS: [&str; 11] = ["crates", "configs", "docs", "examples", "python", "scripts", "tests", "weights", "xtask", ".ci", ".cargo"];

fn is_path_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || "_./*-".contains(c)
}

/// Every word of `text` that reads as a repository file: a path under one of [`TRACKED_DIRS`], or
/// any `*.md`. Placeholders (`<name>`, `{1,2,3}`, `…`) are left out; `*` is a pattern.
fn named_paths(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let chars: Vec<char> = text.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        if !is_path_char(chars[i]) {
            i += 1;
            continue;
        }
        let start = i;
        while i < chars.len() && is_path_char(chars[i]) {
            i += 1;
        }
        let before = if start > 0 { chars[start - 1] } else { ' ' };
        let after = chars.get(i).copied().unwrap_or(' ');
        if "<{…$~".contains(before) || "<>{}…".contains(after) || before.is_ascii_alphanumeric() {
            continue; // part of a placeholder, a variable or a longer word
        }
        let word: String = chars[start..i].iter().collect::<String>().trim_end_matches(['.', '-']).to_string();
        let word = word.strip_prefix("./").unwrap_or(&word).to_string();
        if word.starts_with('/') || word.contains("..") || word.contains("//") {
            continue; // absolute, relative to elsewhere, or a URL
        }
        let first = word.split('/').next().unwrap_or("");
        if (word.contains('/') && TRACKED_DIRS.contains(&first)) || (word.ends_with(".md") && word.len() > 3) {
            out.insert(word);
        }
    }
    out
}

/// Whether `pattern` (path components, `*` within a component) names something under `dir`.
fn exists(dir: &Path, pattern: &str) -> bool {
    let (head, rest) = pattern.split_once('/').map_or((pattern, None), |(h, r)| (h, Some(r).filter(|r| !r.is_empty())));
    let matches = |name: &str| {
        let parts: Vec<&str> = head.split('*').collect();
        if parts.len() == 1 {
            return name == head;
        }
        let mut at = 0;
        for (k, p) in parts.iter().enumerate() {
            match name[at..].find(p) {
                Some(j) if k > 0 || j == 0 => at += j + p.len(),
                _ => return false,
            }
        }
        parts.last().is_some_and(|l| l.is_empty() || name.ends_with(l))
    };
    let Ok(entries) = std::fs::read_dir(dir) else { return false };
    entries.filter_map(|e| e.ok()).any(|e| {
        let name = e.file_name().to_string_lossy().into_owned();
        matches(&name) && rest.is_none_or(|r| exists(&e.path(), r))
    })
}

/// The paths of `doc`'s text that exist neither from the root nor from the doc's own folder.
fn missing_paths(doc: &str, text: &str) -> Vec<String> {
    let here = Path::new(doc).parent().map(|p| root().join(p)).unwrap_or_else(root);
    named_paths(text).into_iter().filter(|p| !exists(&root(), p) && !exists(&here, p)).collect()
}

/// The code of `text`, where commands and keys are written: each fenced block with its language,
/// and each span in backticks (language `""`).
fn code_of(text: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut fence: Option<String> = None;
    let mut block = String::new();
    for line in text.lines() {
        if let Some(lang) = line.trim_start().strip_prefix("```") {
            match fence.take() {
                Some(l) => out.push((l, std::mem::take(&mut block))),
                None => fence = Some(lang.trim().to_string()),
            }
            continue;
        }
        if fence.is_some() {
            block.push_str(line);
            block.push('\n');
            continue;
        }
        for (k, span) in line.split('`').enumerate() {
            if k % 2 == 1 {
                out.push((String::new(), span.to_string()));
            }
        }
    }
    out
}

/// The words after `smf ` in commands: `smf infer --left …` gives `infer`.
fn subcommands_named(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for (_, code) in code_of(text).into_iter().filter(|(lang, _)| ["", "sh", "bash", "shell", "console"].contains(&lang.as_str())) {
        let words: Vec<&str> = code.split(|c: char| c.is_whitespace() || c == '(' || c == '|').filter(|w| !w.is_empty()).collect();
        for w in words.windows(2) {
            let next = w[1];
            if w[0] == "smf" && next.chars().all(|c| c.is_ascii_lowercase() || c == '-') && !next.starts_with('-') {
                out.insert(next.to_string());
            }
        }
    }
    out
}

fn run_smf(args: &[&str]) -> String {
    let (out, _) = ok(args);
    out
}

/// The subcommands `smf --help` lists.
fn help_subcommands() -> BTreeSet<String> {
    let help = run_smf(&["--help"]);
    let list = &help[help.find("Commands:").expect("smf --help lists its commands")..];
    list.lines()
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|w| *w != "help")
        .map(String::from)
        .collect()
}

/// Table paths and keys of a TOML text, flattened: `finetune.replay`, and per table its keys.
fn toml_tables(text: &str, tables: &mut BTreeSet<String>, keys: &mut BTreeSet<(String, String)>) {
    fn walk(prefix: &str, t: &toml::Table, tables: &mut BTreeSet<String>, keys: &mut BTreeSet<(String, String)>) {
        for (k, v) in t {
            keys.insert((prefix.to_string(), k.clone()));
            let path = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match v {
                toml::Value::Table(sub) => {
                    tables.insert(path.clone());
                    walk(&path, sub, tables, keys);
                }
                toml::Value::Array(items) => {
                    for item in items {
                        if let toml::Value::Table(sub) = item {
                            tables.insert(path.clone());
                            walk(&path, sub, tables, keys);
                        }
                    }
                }
                _ => {}
            }
        }
    }
    let t: toml::Table = text.parse().unwrap_or_else(|e| panic!("not TOML: {e}\n{text}"));
    walk("", &t, tables, keys);
}

/// Every config table and key the binary takes: `smf train --print-config` of the main job and
/// of the paper's recipe, and every config file of `configs/` (network presets, evaluation
/// presets, training configs: each is read by a test).
struct ConfigKeys {
    tables: BTreeSet<String>,
    keys: BTreeSet<(String, String)>,
    main_job: toml::Table,
    /// Per training-config table, every key the binary takes (also those `--print-config` leaves
    /// out at their defaults): what `smf train` lists when a config gives it an unknown one.
    probed: std::sync::Mutex<std::collections::BTreeMap<String, BTreeSet<String>>>,
}

/// The keys `smf train` takes in `table` ("" = the top level): it names them all when a config
/// (over the main job) gives the table a key it does not know.
fn probe_table(table: &str) -> BTreeSet<String> {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("probe.toml");
    let header = if table.is_empty() { String::new() } else { format!("[{table}]\n") };
    std::fs::write(&cfg, format!("extends = \"default\"\n{header}zz_no_such_key = 0\n")).unwrap();
    let o = smf(&["train", "--config", s(&cfg), "--print-config"]);
    let err = stderr(&o);
    // "unknown field `zz_no_such_key`, expected one of `a`, `b`" (or "expected `a` or `b`", "expected `a`")
    let Some(list) = err.split("zz_no_such_key`, expected ").nth(1) else { return BTreeSet::new() };
    let list = list.lines().next().unwrap_or("").trim_start_matches("one of ");
    list.split(", ").flat_map(|k| k.split(" or ")).map(|k| k.trim().trim_matches('`').to_string()).filter(|k| !k.is_empty()).collect()
}

fn config_keys() -> &'static ConfigKeys {
    static C: std::sync::OnceLock<ConfigKeys> = std::sync::OnceLock::new();
    C.get_or_init(read_config_keys)
}

fn read_config_keys() -> ConfigKeys {
    let (mut tables, mut keys) = (BTreeSet::new(), BTreeSet::new());
    let main = run_smf(&["train", "--print-config"]);
    toml_tables(&main, &mut tables, &mut keys);
    let paper = run_smf(&["train", "--config", s(&root().join("configs/train/sam_vit_l_kitti.toml")), "--print-config"]);
    toml_tables(&paper, &mut tables, &mut keys);
    let mut stack = vec![root().join("configs")];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()) {
            if e.is_dir() {
                stack.push(e);
            } else if e.extension().is_some_and(|x| x == "toml") {
                toml_tables(&std::fs::read_to_string(&e).unwrap(), &mut tables, &mut keys);
            }
        }
    }
    ConfigKeys { tables, keys, main_job: main.parse().unwrap(), probed: Default::default() }
}

impl ConfigKeys {
    /// The tables a written table name stands for (`<stage>` is either stage, `*` any suffix).
    fn tables_for(&self, written: &str) -> Vec<String> {
        let stages: Vec<String> = if written.contains("<stage>") {
            ["pretrain", "finetune"].iter().map(|st| written.replace("<stage>", st)).collect()
        } else {
            vec![written.to_string()]
        };
        stages
            .into_iter()
            .flat_map(|t| match t.strip_suffix(".*") {
                Some(prefix) => self.tables.iter().filter(|x| x.starts_with(&format!("{prefix}."))).cloned().collect::<Vec<_>>(),
                None => self.tables.iter().filter(|x| **x == t).cloned().collect(),
            })
            .collect()
    }

    fn has_key(&self, table: Option<&str>, key: &str) -> bool {
        let written = match table {
            Some(t) => self.tables_for(t).iter().any(|t| self.keys.contains(&(t.clone(), key.to_string()))),
            None => self.keys.iter().any(|(_, k)| k == key),
        };
        if written {
            return true;
        }
        // a key that no printed config or file sets (a default `--print-config` leaves out): ask the binary
        let tables: Vec<String> = match table {
            Some(t) => self.tables_for(t),
            None => std::iter::once(String::new()).chain(self.tables.iter().filter(|t| self.main_job_has_table(t)).cloned()).collect(),
        };
        let mut probed = self.probed.lock().unwrap();
        tables.iter().any(|t| probed.entry(t.clone()).or_insert_with(|| probe_table(t)).contains(key))
    }

    fn main_job_has_table(&self, path: &str) -> bool {
        let mut t = &self.main_job;
        for part in path.split('.') {
            match t.get(part) {
                Some(toml::Value::Table(sub)) => t = sub,
                _ => return false,
            }
        }
        true
    }
}

/// Names the docs write as `name = …` that are not config keys: the disparity convention's
/// `x_right = x_left − d` and the keys of a Middlebury calib.txt.
const NOT_CONFIG: [&str; 6] = ["x_right", "doffs", "baseline", "ndisp", "cam0", "cam1"];

/// What is wrong with the config tables and keys written in code spans of `text`: `[table]`,
/// `[table] key`, `[[table]]`, `key = value`.
fn config_problems(text: &str, c: &ConfigKeys) -> Vec<String> {
    let mut bad = Vec::new();
    // spans in backticks, and TOML blocks (other blocks assign variables of their language)
    for (_, code) in code_of(text).into_iter().filter(|(lang, _)| lang.is_empty() || lang == "toml") {
        for line in code.lines() {
            let line = line.trim();
            let (table, rest) = match line.strip_prefix("[[").and_then(|r| r.split_once("]]")).or_else(|| line.strip_prefix('[').and_then(|r| r.split_once(']'))) {
                Some((t, rest)) if !t.is_empty() && t.chars().all(|ch| ch.is_ascii_lowercase() || "_.<>*".contains(ch)) => (Some(t), rest.trim()),
                _ => (None, line),
            };
            if let Some(t) = table {
                if c.tables_for(t).is_empty() {
                    bad.push(format!("[{t}] is no config table"));
                    continue;
                }
            }
            // `[table] key` or `key = value`
            let key_part = rest.split_once(" = ").map_or(rest, |(k, _)| k).trim();
            let is_key = !key_part.is_empty() && key_part.chars().all(|ch| ch.is_ascii_lowercase() || ch == '_' || ch == '.');
            let assignment = rest.contains(" = ");
            if is_key && (table.is_some() || assignment) && !key_part.contains("..") {
                let key = key_part.rsplit('.').next().unwrap_or(key_part);
                if table.is_none() && NOT_CONFIG.contains(&key) {
                    continue;
                }
                if !c.has_key(table, key) {
                    bad.push(format!("{line:?}: no config key {key:?}{}", table.map_or(String::new(), |t| format!(" in [{t}]"))));
                }
            }
        }
    }
    bad
}

/// "the main job's `key = value`" where the main job's `--print-config` has another value.
fn main_job_value_problems(text: &str, c: &ConfigKeys) -> Vec<String> {
    let mut bad = Vec::new();
    let flat = text.replace('\n', " ");
    for (at, _) in flat.match_indices("main job's `") {
        let span = &flat[at + "main job's `".len()..];
        let Some(span) = span.split('`').next() else { continue };
        let Some((key, value)) = span.split_once(" = ") else { continue };
        let Ok(want) = format!("v = {value}").parse::<toml::Table>() else { continue };
        let want = &want["v"];
        let mut found = Vec::new();
        fn find(t: &toml::Table, key: &str, found: &mut Vec<toml::Value>) {
            for (k, v) in t {
                if k == key {
                    found.push(v.clone());
                }
                if let toml::Value::Table(sub) = v {
                    find(sub, key, found);
                }
            }
        }
        find(&c.main_job, key.trim(), &mut found);
        let same = |a: &toml::Value, b: &toml::Value| a == b || a.as_float().or(a.as_integer().map(|i| i as f64)) == b.as_float().or(b.as_integer().map(|i| i as f64));
        if !found.iter().any(|v| same(v, want)) {
            bad.push(format!("the main job's `{span}`, but `smf train --print-config` says {key} = {found:?}"));
        }
    }
    bad
}

/// Work-period labels (a numbered one, or "this …" of it) that a reader cannot date.
fn session_labels(text: &str) -> Vec<String> {
    let lower = text.to_lowercase();
    let mut bad = Vec::new();
    for (at, _) in lower.match_indices("session") {
        let after = &lower[at + "session".len()..];
        let before = &lower[..at];
        let numbered = after.strip_prefix(' ').and_then(|a| a.chars().next()).is_some_and(|c| c.is_ascii_digit()) || after.starts_with("s ");
        let relative = ["this ", "previous ", "last ", "next ", "that ", "the "].iter().any(|w| before.ends_with(w));
        if numbered || relative {
            let from = (0..=at.saturating_sub(30)).rev().find(|&i| lower.is_char_boundary(i)).unwrap_or(0);
            let to = ((at + 20).min(lower.len())..=lower.len()).find(|&i| lower.is_char_boundary(i)).unwrap_or(lower.len());
            bad.push(lower[from..to].replace('\n', " "));
        }
    }
    bad
}

/// Fenced blocks of `text` without a language, and shell blocks without a `run:` or `example:`
/// marker on the line before (or with a `run:` that names no test reading `doc`).
fn block_problems(doc: &str, text: &str) -> Vec<String> {
    let mut bad = Vec::new();
    let lines: Vec<&str> = text.lines().collect();
    let mut open = false;
    for (n, line) in lines.iter().enumerate() {
        let t = line.trim_start();
        if !t.starts_with("```") {
            continue;
        }
        if open {
            open = false;
            continue;
        }
        open = true;
        let lang = t.trim_start_matches('`').trim();
        if lang.is_empty() {
            bad.push(format!("{doc}:{}: a fenced block without a language (sh for commands, text for output)", n + 1));
            continue;
        }
        if !["sh", "bash", "shell", "console"].contains(&lang) {
            continue;
        }
        let marker = lines[..n].iter().rev().find(|l| !l.trim().is_empty()).map_or("", |l| l.trim());
        if let Some(reason) = marker.strip_prefix("<!-- example:").and_then(|r| r.strip_suffix("-->")) {
            if reason.split_whitespace().count() < 3 {
                bad.push(format!("{doc}:{}: an example without its reason", n + 1));
            }
        } else if let Some(test) = marker.strip_prefix("<!-- run:").and_then(|r| r.strip_suffix("-->")) {
            let (file, func) = test.trim().split_once("::").unwrap_or((test.trim(), ""));
            let body = std::fs::read_to_string(root().join(file)).unwrap_or_default();
            let doc_name = Path::new(doc).file_name().unwrap().to_string_lossy().into_owned();
            if func.is_empty() || !body.contains(&format!("fn {func}(")) || !body.contains(&doc_name) {
                bad.push(format!("{doc}:{}: `run: {}` names no test function of a file that reads {doc_name}", n + 1, test.trim()));
            }
        } else {
            bad.push(format!("{doc}:{}: a shell block neither run by a test (<!-- run: file::fn -->) nor marked <!-- example: why -->", n + 1));
        }
    }
    bad
}

/// The `SMF_*` variables the code reads (string literals in `crates/*/src`, build scripts and
/// `xtask/src`), less the two that are not the user's: `SMF_TORCH_VERSION` (set by smf-build for
/// `env!`) and `SMF_DIST_NCCL` (a C++ define).
fn env_vars_read() -> BTreeSet<String> {
    let mut files = Vec::new();
    let mut stack = vec![root().join("crates"), root().join("xtask/src")];
    while let Some(d) = stack.pop() {
        for p in std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().path()) {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            if p.is_dir() && name != "tests" && name != "target" {
                stack.push(p);
            } else if name.ends_with(".rs") {
                files.push(p);
            }
        }
    }
    let mut out = BTreeSet::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        for piece in text.split("\"SMF_").skip(1) {
            let name: String = piece.chars().take_while(|c| c.is_ascii_uppercase() || *c == '_').collect();
            if piece[name.len()..].starts_with('"') {
                out.insert(format!("SMF_{name}"));
            }
        }
    }
    out.remove("SMF_TORCH_VERSION");
    out.remove("SMF_DIST_NCCL");
    out
}

#[test]
fn the_checks_catch_what_issue_39_found() {
    // each checker on the claims the issue found untrue, so a pass below means something
    assert_eq!(missing_paths("README.md", "proxy labels, notes/self_supervised_stereo.md). The contract line (DESIGN.md)"), ["DESIGN.md", "notes/self_supervised_stereo.md"]);
    assert!(missing_paths("docs/paper.md", "see `shared/notes/data.md`, [x](rig.md), `crates/smf-core/src/warp.rs::f`, `configs/train/pretrain_dinov2_vit_s*.toml`, `runs/x.md`?").contains(&"shared/notes/data.md".to_string()));
    assert_eq!(missing_paths("docs/paper.md", "[x](rig.md), `crates/smf-core/src/warp.rs::f`, `configs/train/pretrain_dinov2_vit_s*.toml`, `configs/<name>.toml`"), Vec::<String>::new());
    assert_eq!(subcommands_named("`smf infer --left L`, `smf teleport`, `smf-cli`\n```sh\nsmf range --left a\n```\n```text\nno smf dependency\n```\n"), ["infer", "range", "teleport"].map(String::from).into());
    assert_eq!(session_labels(&format!("Result, {} 11: … the previous session saw … `ort.InferenceSession`", "session")).len(), 2);
    let c = config_keys();
    assert_eq!(main_job_value_problems("the main job's `eval_every = 0.5` and", c).len(), 1);
    assert!(main_job_value_problems("the main job's `occlusion_ramp_steps = 0.625`", c).is_empty());
    assert_eq!(config_problems("`[finetune.replay]`, `[finetune] eval_evry`, `[nope]`, `teacher = { suffix = \".sgbm.pfm\" }`, `[losses.supervised] max_disparity`", c).len(), 2);
    assert_eq!(block_problems("README.md", "```\nsmf x\n```\n\n```sh\nsmf y\n```\n<!-- example: needs a camera -->\n```sh\nsmf z\n```\n").len(), 2);
}

#[test]
fn every_file_the_docs_name_is_in_the_repository() {
    let bad: Vec<String> = docs().iter().flat_map(|(doc, text)| missing_paths(doc, text).into_iter().map(move |p| format!("{doc}: {p}"))).collect();
    assert!(bad.is_empty(), "files the docs name that the repository lacks:\n{}", bad.join("\n"));
}

#[test]
fn every_subcommand_the_docs_name_is_the_binarys_and_the_layout_lists_them_all() {
    let have = help_subcommands();
    for want in ["infer", "eval", "train", "teacher", "rectify", "range", "export", "convert", "doctor"] {
        assert!(have.contains(want), "smf --help lacks {want}: {have:?}");
    }
    let bad: Vec<String> = docs().iter().flat_map(|(doc, text)| subcommands_named(text).into_iter().filter(|c| !have.contains(c)).map(move |c| format!("{doc}: smf {c}"))).collect();
    assert!(bad.is_empty(), "subcommands the binary does not have:\n{}", bad.join("\n"));
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let row = readme.lines().find(|l| l.starts_with("| `crates/smf-cli` |")).expect("the README's layout row of smf-cli");
    let missing: Vec<&String> = have.iter().filter(|c| !row.contains(&format!("`{c}`"))).collect();
    assert!(missing.is_empty(), "the README's layout row of smf-cli leaves out {missing:?}: {row}");
}

/// Each `smf <subcommand> … --flag …` of the docs' code: (subcommand, flag).
fn flags_named(text: &str) -> BTreeSet<(String, String)> {
    let mut out = BTreeSet::new();
    for (_, code) in code_of(text) {
        for line in code.replace("\\\n", " ").lines() {
            let line = line.split(" # ").next().unwrap_or(line);
            let words: Vec<&str> = line.split_whitespace().collect();
            let Some(at) = words.iter().position(|w| *w == "smf") else { continue };
            let Some(sub) = words.get(at + 1).filter(|w| w.chars().all(|c| c.is_ascii_lowercase())) else { continue };
            for w in &words[at + 2..] {
                if *w == "smf" || w.starts_with('|') || w.starts_with(';') {
                    break;
                }
                if let Some(flag) = w.strip_prefix("--") {
                    let flag: String = flag.chars().take_while(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '-').collect();
                    if !flag.is_empty() {
                        out.insert((sub.to_string(), format!("--{flag}")));
                    }
                }
            }
        }
    }
    out
}

#[test]
fn every_flag_the_docs_give_a_subcommand_is_the_binarys() {
    let named: Vec<(String, BTreeSet<(String, String)>)> = docs().into_iter().map(|(doc, text)| (doc, flags_named(&text))).collect();
    let subs: BTreeSet<String> = named.iter().flat_map(|(_, f)| f.iter().map(|(sub, _)| sub.clone())).collect();
    let help: std::collections::BTreeMap<String, String> =
        std::thread::scope(|sc| subs.iter().map(|sub| (sub.clone(), sc.spawn(move || run_smf(&[sub, "--help"])))).collect::<Vec<_>>().into_iter().map(|(sub, h)| (sub, h.join().unwrap())).collect());
    let mut bad = Vec::new();
    for (doc, flags) in &named {
        for (sub, flag) in flags {
            if !help[sub].split(|c: char| c.is_whitespace() || c == ',').any(|w| w == flag) {
                bad.push(format!("{doc}: smf {sub} {flag}"));
            }
        }
    }
    assert!(bad.is_empty(), "flags the binary does not take:\n{}", bad.join("\n"));
}

/// The tasks `cargo xtask help` lists (its `HELP` text in xtask/src/main.rs).
fn xtask_tasks() -> BTreeSet<String> {
    let src = std::fs::read_to_string(root().join("xtask/src/main.rs")).unwrap();
    let help = &src[src.find("tasks:\n").expect("xtask's HELP lists its tasks")..];
    let help = &help[..help.find("\";").unwrap_or(help.len())];
    let mut tasks: BTreeSet<String> = help.lines().filter(|l| l.starts_with("  ") && !l.starts_with("   ")).filter_map(|l| l.split_whitespace().next()).map(String::from).collect();
    tasks.insert("help".into());
    tasks
}

#[test]
fn every_xtask_the_docs_name_is_one() {
    let tasks = xtask_tasks();
    assert!(tasks.contains("train") && tasks.contains("device-pack"), "{tasks:?}");
    let mut bad = Vec::new();
    for (doc, text) in docs() {
        for piece in text.split("cargo xtask ").skip(1) {
            let task: String = piece.chars().take_while(|c| c.is_ascii_lowercase() || *c == '-').collect();
            if !task.is_empty() && !tasks.contains(&task) {
                bad.push(format!("{doc}: cargo xtask {task}"));
            }
        }
    }
    assert!(bad.is_empty(), "xtask tasks that do not exist (cargo xtask help lists {tasks:?}):\n{}", bad.join("\n"));
}

#[test]
fn the_presets_are_the_binarys_and_listed_where_a_user_looks() {
    let help = run_smf(&["infer", "--help"]);
    let config_help = &help[help.find("--config").expect("--config in smf infer --help")..];
    let config_help = &config_help[..config_help.find("\n  -").unwrap_or(config_help.len())];
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let list = &readme[readme.find("Network configs are in").expect("the README's preset list")..];
    let list = &list[..list.find(" training configs").unwrap_or(list.len())];
    for p in smf_stereo::config::PRESETS {
        assert!(config_help.contains(p), "smf infer --help's --config leaves out {p}:\n{config_help}");
        assert!(list.contains(&format!("`{p}`")), "the README's preset list leaves out {p}: {list}");
        assert!(root().join(format!("configs/{p}.toml")).is_file(), "configs/{p}.toml");
    }
    // `smf eval --preset X` in the docs
    let names: Vec<&str> = smf_data::spec::EVAL_PRESETS.iter().map(|p| p.0).collect();
    for (doc, text) in docs() {
        for (_, code) in code_of(&text) {
            for piece in code.split("--preset ").skip(1) {
                let name: String = piece.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
                assert!(names.contains(&name.as_str()), "{doc}: --preset {name} is not one of {names:?}");
            }
        }
    }
}

#[test]
fn every_config_table_and_key_the_docs_name_is_the_binarys() {
    let c = config_keys();
    let mut bad = Vec::new();
    for (doc, text) in docs() {
        bad.extend(config_problems(&text, c).into_iter().map(|b| format!("{doc}: {b}")));
        bad.extend(main_job_value_problems(&text, c).into_iter().map(|b| format!("{doc}: {b}")));
    }
    assert!(bad.is_empty(), "config tables, keys or values the binary does not have:\n{}", bad.join("\n"));
}

#[test]
fn every_shell_block_is_run_by_a_test_or_marked_as_an_example() {
    let mut bad = Vec::new();
    for doc in ["README.md", "docs/rig.md"] {
        bad.extend(block_problems(doc, &std::fs::read_to_string(root().join(doc)).unwrap()));
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn the_docs_carry_dates_not_work_periods_and_document_every_variable() {
    let bad: Vec<String> = docs().iter().flat_map(|(doc, text)| session_labels(text).into_iter().map(move |b| format!("{doc}: …{b}…"))).collect();
    assert!(bad.is_empty(), "work-period labels (give the date or commit instead):\n{}", bad.join("\n"));
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let vars = env_vars_read();
    assert!(vars.contains("SMF_WEIGHTS_DIR") && vars.contains("SMF_FFMPEG"), "{vars:?}");
    let undocumented: Vec<&String> = vars.iter().filter(|v| !readme.contains(&format!("`{v}`"))).collect();
    assert!(undocumented.is_empty(), "environment variables the code reads and the README does not document: {undocumented:?}");
}
