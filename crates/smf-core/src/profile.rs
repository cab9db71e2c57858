//! Per-stage wall time of a forward pass, for finding where the time goes (the benchmark's
//! per-stage profile, `smf-bench --profile`). Code marks a stage with `let _s = profile::span("…")`;
//! while profiling is off (the default) a span is one relaxed atomic load and records nothing.
//! While on, each span adds its elapsed time to its name's total (spans of one name may nest in
//! others: totals are inclusive, the report names both, each stage with the depth it first ran
//! at). A [`whole`] span times a stage that runs other marked stages (the flipped pass of the
//! left-right check runs the whole network again) as one: the spans inside it record nothing.
//! On CUDA, [`enable`] with the device makes every span synchronise before reading the clock, so
//! kernels are charged to the stage that launched them. [`profiled`] runs one call under the
//! profile and gives its table (what `smf infer --profile` prints).

use std::cell::RefCell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

static ENABLED: AtomicBool = AtomicBool::new(false);

thread_local! {
    static STATE: RefCell<State> = RefCell::new(State::default());
}

#[derive(Default)]
struct State {
    sync: Option<tch::Device>,
    totals: Vec<StageTime>,
    /// Recording spans open now.
    depth: u32,
    /// [`whole`] spans open now: while any is, spans record nothing.
    muted: u32,
}

/// One stage's accumulated time.
#[derive(Debug, Clone, PartialEq)]
pub struct StageTime {
    /// The span's name, e.g. `head.volume_1/8`.
    pub name: &'static str,
    /// Total elapsed time over every span of this name.
    pub total: Duration,
    /// How many spans of this name ended.
    pub count: u32,
    /// How many recording spans were open around its first one (0: a top-level stage).
    pub depth: u32,
}

/// Start (clearing earlier totals) or stop recording on this thread's spans; `sync` is the CUDA
/// device to synchronise at each span's ends (`None` on the CPU).
pub fn enable(on: bool, sync: Option<tch::Device>) {
    STATE.with(|s| *s.borrow_mut() = State { sync: sync.filter(|d| d.is_cuda()), ..State::default() });
    ENABLED.store(on, Ordering::Relaxed);
}

/// The totals recorded since [`enable`], in the order the stages first ended.
pub fn take() -> Vec<StageTime> {
    STATE.with(|s| std::mem::take(&mut s.borrow_mut().totals))
}

fn synchronize() {
    if let Some(d) = STATE.with(|s| s.borrow().sync) {
        crate::device::synchronize(d);
    }
}

/// A stage in progress; records its time when dropped.
#[must_use = "a span measures until it is dropped"]
pub struct Span {
    name: &'static str,
    /// Its start and depth while it records; `None` while profiling is off or muted.
    start: Option<(Instant, u32)>,
    whole: bool,
}

/// Mark the stage `name` until the returned guard is dropped.
pub fn span(name: &'static str) -> Span {
    open(name, false)
}

/// Mark the stage `name` as one: the spans that run inside it record nothing (e.g. a second
/// network pass, charged to the aid that needs it, not to the network's stages).
pub fn whole(name: &'static str) -> Span {
    open(name, true)
}

fn open(name: &'static str, whole: bool) -> Span {
    if !ENABLED.load(Ordering::Relaxed) || STATE.with(|s| s.borrow().muted > 0) {
        return Span { name, start: None, whole };
    }
    synchronize();
    let depth = STATE.with(|s| {
        let mut s = s.borrow_mut();
        s.depth += 1;
        s.muted += u32::from(whole);
        s.depth - 1
    });
    Span { name, start: Some((Instant::now(), depth)), whole }
}

impl Drop for Span {
    fn drop(&mut self) {
        let Some((start, depth)) = self.start else { return };
        synchronize();
        let elapsed = start.elapsed();
        STATE.with(|s| {
            let s = &mut *s.borrow_mut();
            s.depth -= 1;
            s.muted -= u32::from(self.whole);
            match s.totals.iter_mut().find(|t| t.name == self.name) {
                Some(t) => {
                    t.total += elapsed;
                    t.count += 1;
                }
                None => s.totals.push(StageTime { name: self.name, total: elapsed, count: 1, depth }),
            }
        });
    }
}

/// Run `f`, profiled when `on` (synchronising on `sync` when it is a CUDA device), and give its
/// [`table`] under `title` (`None` when off). Recording stops afterwards.
pub fn profiled<T>(on: bool, sync: Option<tch::Device>, title: &str, f: impl FnOnce() -> T) -> (T, Option<String>) {
    if !on {
        return (f(), None);
    }
    enable(true, sync);
    let start = Instant::now();
    let out = f();
    let total = start.elapsed();
    let stages = take();
    enable(false, None);
    (out, Some(table(title, &stages, total)))
}

fn ms(d: Duration) -> f64 {
    1e3 * d.as_secs_f64()
}

/// The stages of one profiled call as a table: a header, one line per stage in the order they
/// first ended (`name`, indented by depth, `ms`, `calls`, `share` of `total`), the time of the
/// call outside every top-level stage (`(rest)`), and the `total`.
pub fn table(title: &str, stages: &[StageTime], total: Duration) -> String {
    let width = stages.iter().map(|s| s.name.chars().count() + 2 * s.depth as usize).max().unwrap_or(0).max(12);
    let share = |d: Duration| 100.0 * d.as_secs_f64() / total.as_secs_f64().max(1e-12);
    let row = |name: String, d: Duration, calls: String| format!("  {name:<width$}  {:>10.3}  {calls:>5}  {:>6.1}%\n", ms(d), share(d));
    let mut out = format!("profile {title}:\n  {:<width$}  {:>10}  {:>5}  {:>7}\n", "stage", "ms", "calls", "share");
    for s in stages {
        out += &row(format!("{}{}", "  ".repeat(s.depth as usize), s.name), s.total, s.count.to_string());
    }
    let top: Duration = stages.iter().filter(|s| s.depth == 0).map(|s| s.total).sum();
    out += &row("(rest)".into(), total.saturating_sub(top), String::new());
    out += &row("total".into(), total, String::new());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Recording is switched on for the whole process: the tests that switch it take turns.
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());

    #[test]
    fn spans_record_only_while_enabled_and_accumulate_by_name() {
        let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
        {
            let _s = span("off");
        }
        enable(true, None);
        for _ in 0..3 {
            let _s = span("a");
            std::thread::sleep(Duration::from_millis(2));
            let _inner = span("a.inner");
        }
        let totals = take();
        enable(false, None);
        let names: Vec<_> = totals.iter().map(|t| (t.name, t.count, t.depth)).collect();
        assert_eq!(names, [("a.inner", 3, 1), ("a", 3, 0)]);
        assert!(totals[1].total >= Duration::from_millis(6) && totals[1].total >= totals[0].total);
        let _s = span("after");
        drop(_s);
        assert!(take().is_empty());
    }

    #[test]
    fn a_whole_span_mutes_the_spans_inside_and_the_table_lists_every_stage() {
        let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
        let ((), table) = profiled(true, None, "pair", || {
            {
                let _s = span("net");
                let _inner = span("net.part");
                std::thread::sleep(Duration::from_millis(2));
            }
            let _w = whole("aid");
            let _muted = span("net.part");
            std::thread::sleep(Duration::from_millis(2));
        });
        let table = table.unwrap();
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 7, "{table}");
        assert!(lines[0].starts_with("profile pair:") && lines[1].contains("stage"), "{table}");
        for (line, name) in lines[2..].iter().zip(["    net.part", "  net", "  aid", "  (rest)", "  total"]) {
            assert!(line.starts_with(name), "{line:?} should be {name:?}");
        }
        assert!(lines[2].contains("  1  "), "net.part ran once (the muted one is not counted): {table}");
        assert!(!ENABLED.load(Ordering::Relaxed) && span("x").start.is_none(), "recording stops after the call");
        let (v, none) = profiled(false, None, "off", || 7);
        assert_eq!((v, none), (7, None));
    }
}
