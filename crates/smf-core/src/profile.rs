//! Per-stage wall time of a forward pass, for finding where the time goes (the benchmark's
//! per-stage profile, `smf-bench --profile`). Code marks a stage with `let _s = profile::span("…")`;
//! while profiling is off (the default) a span is one relaxed atomic load and records nothing.
//! While on, each span adds its elapsed time to its name's total (spans of one name may nest in
//! others: totals are inclusive, the report names both). On CUDA, [`enable`] with the device makes
//! every span synchronise before reading the clock, so kernels are charged to the stage that
//! launched them.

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
}

/// Start (clearing earlier totals) or stop recording on this thread's spans; `sync` is the CUDA
/// device to synchronise at each span's ends (`None` on the CPU).
pub fn enable(on: bool, sync: Option<tch::Device>) {
    STATE.with(|s| *s.borrow_mut() = State { sync: sync.filter(|d| d.is_cuda()), totals: Vec::new() });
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
    start: Option<Instant>,
}

/// Mark the stage `name` until the returned guard is dropped.
pub fn span(name: &'static str) -> Span {
    if !ENABLED.load(Ordering::Relaxed) {
        return Span { name, start: None };
    }
    synchronize();
    Span { name, start: Some(Instant::now()) }
}

impl Drop for Span {
    fn drop(&mut self) {
        let Some(start) = self.start else { return };
        synchronize();
        let elapsed = start.elapsed();
        STATE.with(|s| {
            let totals = &mut s.borrow_mut().totals;
            match totals.iter_mut().find(|t| t.name == self.name) {
                Some(t) => {
                    t.total += elapsed;
                    t.count += 1;
                }
                None => totals.push(StageTime { name: self.name, total: elapsed, count: 1 }),
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_record_only_while_enabled_and_accumulate_by_name() {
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
        let names: Vec<_> = totals.iter().map(|t| (t.name, t.count)).collect();
        assert_eq!(names, [("a.inner", 3), ("a", 3)]);
        assert!(totals[1].total >= Duration::from_millis(6) && totals[1].total >= totals[0].total);
        let _s = span("after");
        drop(_s);
        assert!(take().is_empty());
    }
}
