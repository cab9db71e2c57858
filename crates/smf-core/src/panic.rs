//! Running third-party decoders that may panic on corrupt input: the panic becomes an error
//! message, and its text is not printed (the caller reports the error, naming the file).

use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Once;

thread_local! {
    /// Set while [`catch_quietly`] runs on this thread: its panics are not printed.
    static QUIET: Cell<bool> = const { Cell::new(false) };
}

static HOOK: Once = Once::new();

/// Install, once, a panic hook that stays silent on a thread inside [`catch_quietly`] and
/// otherwise hands over to the hook that was there before.
fn install_hook() {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(Cell::get) {
                previous(info);
            }
        }));
    });
}

/// Run `f` on this thread; a panic inside it is returned as `Err(message)` instead of unwinding
/// further, and is not printed. Only for code that owns all it touches (a decoder reading a
/// buffer of its own), so no state is left half-updated.
pub fn catch_quietly<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    install_hook();
    let before = QUIET.with(|q| q.replace(true));
    let out = catch_unwind(AssertUnwindSafe(f));
    QUIET.with(|q| q.set(before));
    out.map_err(|payload| match (payload.downcast_ref::<&str>(), payload.downcast_ref::<String>()) {
        (Some(s), _) => s.to_string(),
        (_, Some(s)) => s.clone(),
        _ => "panic without a message".to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_its_message_and_values_pass_through() {
        assert_eq!(catch_quietly(|| 7), Ok(7));
        let e = catch_quietly(|| -> u8 { panic!("bad block {}", 3) }).unwrap_err();
        assert_eq!(e, "bad block 3");
        // the thread is usable again and panics elsewhere are not silenced
        assert!(!QUIET.with(Cell::get));
    }
}
