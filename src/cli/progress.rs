//! Progress bars for `sdt run` (indicatif), and a tracing writer that keeps log lines from
//! tearing the bars.

use std::collections::HashMap;
use std::io::Write;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::exec::ProgressSink;

static MULTI: OnceLock<MultiProgress> = OnceLock::new();

/// The process-wide bar set (hidden when stderr is not a terminal).
pub fn multi() -> &'static MultiProgress {
    MULTI.get_or_init(|| {
        let m = MultiProgress::new();
        if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            m.set_draw_target(ProgressDrawTarget::hidden());
        }
        m
    })
}

/// Hides all bars (for `--json` and `-q`).
pub fn hide() {
    multi().set_draw_target(ProgressDrawTarget::hidden());
}

/// A `MakeWriter` for tracing that suspends the bars while a line is written.
#[derive(Clone, Copy, Default)]
pub struct SuspendingStderr;

/// The writer handed out by [`SuspendingStderr`].
pub struct SuspendWriter(Vec<u8>);

impl Write for SuspendWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Drop for SuspendWriter {
    fn drop(&mut self) {
        let buf = std::mem::take(&mut self.0);
        multi().suspend(|| {
            let _ = std::io::stderr().write_all(&buf);
        });
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for SuspendingStderr {
    type Writer = SuspendWriter;
    fn make_writer(&'a self) -> Self::Writer {
        SuspendWriter(Vec::new())
    }
}

/// Bars for a run: one overall bar and one per running node.
pub struct RunBars {
    total: ProgressBar,
    nodes: Mutex<HashMap<String, ProgressBar>>,
    quiet: bool,
}

impl RunBars {
    /// Bars for `total` nodes.
    pub fn new(total: usize, quiet: bool) -> Arc<Self> {
        let bar = multi().add(ProgressBar::new(total as u64));
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} nodes {msg} (ETA {eta})",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.enable_steady_tick(Duration::from_millis(200));
        Arc::new(Self {
            total: bar,
            nodes: Mutex::new(HashMap::new()),
            quiet,
        })
    }

    /// One more node done.
    pub fn done_one(&self, line: Option<&str>) {
        self.total.inc(1);
        if let Some(l) = line
            && !self.quiet
        {
            self.total.println(l);
        }
    }

    /// Removes all bars.
    pub fn finish(&self) {
        self.total.finish_and_clear();
        for (_, b) in self.nodes.lock().expect("bars").drain() {
            b.finish_and_clear();
        }
    }
}

impl ProgressSink for RunBars {
    fn started(&self, node: &str) {
        let b = multi().add(ProgressBar::new(1000));
        b.set_style(
            ProgressStyle::with_template("  {prefix:40!} {bar:20} {percent:>3}% {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        b.set_prefix(node.to_string());
        self.nodes.lock().expect("bars").insert(node.to_string(), b);
    }
    fn update(&self, node: &str, fraction: f64, message: &str) {
        if let Some(b) = self.nodes.lock().expect("bars").get(node) {
            b.set_position((fraction * 1000.0) as u64);
            b.set_message(message.to_string());
        }
    }
    fn finished(&self, node: &str) {
        if let Some(b) = self.nodes.lock().expect("bars").remove(node) {
            b.finish_and_clear();
            multi().remove(&b);
        }
    }
    fn println(&self, line: &str) {
        if !self.quiet {
            self.total.println(line);
        }
    }
}
