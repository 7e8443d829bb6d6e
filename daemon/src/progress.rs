//! Progress for a person watching: indicatif bars and spinners on stderr
//! when it is a terminal (DESIGN §3), nothing otherwise — pipelines and
//! logs get the JSON result and the `tracing` events instead.
//!
//! One `MultiProgress` for the process. A job (`jnd watch`) or a one-shot
//! command runs under a [`Task`]: a spinner line naming the input, whose
//! message is the current stage ([`stage`]) and which becomes a bar while a
//! stage counts its steps ([`Task::counter`]). Log lines pass above the
//! bars through [`LogWriter`], so they never tear a bar. `JND_PROGRESS=0`
//! turns the bars off on a terminal too.

use std::cell::RefCell;
use std::io::{IsTerminal, Write};
use std::sync::OnceLock;
use std::time::Duration;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Whether bars are drawn: stderr is a terminal and `JND_PROGRESS` is not "0".
pub fn attended() -> bool {
    static ATTENDED: OnceLock<bool> = OnceLock::new();
    *ATTENDED.get_or_init(|| std::io::stderr().is_terminal() && std::env::var("JND_PROGRESS").map_or(true, |v| v != "0"))
}

fn multi() -> &'static MultiProgress {
    static MULTI: OnceLock<MultiProgress> = OnceLock::new();
    MULTI.get_or_init(|| MultiProgress::with_draw_target(if attended() { ProgressDrawTarget::stderr_with_hz(10) } else { ProgressDrawTarget::hidden() }))
}

thread_local! {
    static CURRENT: RefCell<Option<ProgressBar>> = const { RefCell::new(None) };
}

const SPINNER: &str = "{spinner} {prefix:.bold} {msg} ({elapsed})";
const BAR: &str = "{spinner} {prefix:.bold} {msg} [{bar:30}] {pos}/{len} ({elapsed}, {eta} left)";

/// A line on the terminal for one piece of work, current on the thread
/// that made it until dropped (then it disappears; the log says the rest).
pub struct Task {
    bar: ProgressBar,
}

impl Task {
    pub fn new(name: &str) -> Task {
        let bar = multi().add(ProgressBar::new_spinner());
        bar.set_style(ProgressStyle::with_template(SPINNER).expect("valid template"));
        bar.set_prefix(name.to_string());
        if attended() {
            bar.enable_steady_tick(Duration::from_millis(120));
        }
        CURRENT.with(|c| *c.borrow_mut() = Some(bar.clone()));
        Task { bar }
    }

    pub fn set_message(&self, msg: String) {
        self.bar.set_message(msg);
    }

    /// A callback for a stage that counts steps (possibly from other
    /// threads): `(stage, done, total)` shows as a bar.
    pub fn counter(&self) -> impl Fn(&str, usize, usize) + Send + Sync + 'static {
        let bar = self.bar.clone();
        move |stage: &str, done: usize, total: usize| {
            if bar.length() != Some(total as u64) || bar.message() != stage {
                bar.set_style(ProgressStyle::with_template(BAR).expect("valid template").progress_chars("=> "));
                bar.set_length(total as u64);
                bar.set_message(stage.to_string());
            }
            bar.set_position(done as u64);
        }
    }
}

impl Drop for Task {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
        multi().remove(&self.bar);
        CURRENT.with(|c| *c.borrow_mut() = None);
    }
}

/// The current stage of this thread's task, as its spinner's message
/// (back to a spinner if it was counting); also an info event. Without a
/// task, on a terminal, a line `… msg`.
pub fn stage(msg: std::fmt::Arguments<'_>) {
    let shown = CURRENT.with(|c| {
        c.borrow().as_ref().map(|bar| {
            bar.set_style(ProgressStyle::with_template(SPINNER).expect("valid template"));
            bar.set_message(msg.to_string());
        })
    });
    if shown.is_none() && attended() {
        let _ = multi().println(format!("… {msg}"));
    }
    tracing::info!("{msg}");
}

/// Writes log lines to stderr above the bars.
#[derive(Clone, Copy)]
pub struct LogWriter;

impl Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if attended() {
            multi().suspend(|| std::io::stderr().write_all(buf))?;
        } else {
            std::io::stderr().write_all(buf)?;
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for LogWriter {
    type Writer = LogWriter;

    fn make_writer(&'a self) -> LogWriter {
        *self
    }
}
