//! The signals that ask a run to stop, counted: SIGTERM (systemd's stop), SIGINT (Ctrl-C),
//! SIGHUP (a closed terminal) and SIGQUIT. The first asks for a safe end (the daemon lands),
//! the second for the motors cut now. SIGUSR1 and SIGUSR2 are received and ignored (never
//! the default action, which would kill the process in flight); SIGPIPE is ignored by the
//! Rust runtime, so a closed pipe is a write error, not a death.

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::thread::JoinHandle;

use signal_hook::consts::{SIGHUP, SIGINT, SIGQUIT, SIGTERM, SIGUSR1, SIGUSR2};
use signal_hook::iterator::{Handle, Signals};

/// The signals that count as stop requests.
pub const STOP_SIGNALS: [i32; 4] = [SIGTERM, SIGINT, SIGHUP, SIGQUIT];

/// A watcher of the stop signals (see the module docs), counting them until dropped.
#[derive(Debug)]
pub struct StopSignals {
    count: Arc<AtomicU32>,
    handle: Handle,
    thread: Option<JoinHandle<()>>,
}

impl StopSignals {
    /// Starts watching.
    ///
    /// # Errors
    /// The handlers or the watcher thread could not be set up.
    pub fn install() -> std::io::Result<Self> {
        let mut signals = Signals::new(STOP_SIGNALS.iter().chain(&[SIGUSR1, SIGUSR2]))?;
        let handle = signals.handle();
        let count = Arc::new(AtomicU32::new(0));
        let counter = Arc::clone(&count);
        let thread = std::thread::Builder::new()
            .name("heli-signals".into())
            .spawn(move || {
                for signal in signals.forever() {
                    if signal == SIGUSR1 || signal == SIGUSR2 {
                        tracing::info!(
                            signal,
                            "signal ignored (only SIGTERM, SIGINT, SIGHUP and SIGQUIT stop heli)"
                        );
                        continue;
                    }
                    let n = counter.fetch_add(1, Ordering::Relaxed) + 1;
                    if n == 1 {
                        tracing::warn!(
                            signal,
                            "stop requested: finishing safely (a second signal cuts the motors)"
                        );
                    } else {
                        tracing::warn!(signal, "second stop request: cutting the motors");
                    }
                }
            })?;
        Ok(Self {
            count,
            handle,
            thread: Some(thread),
        })
    }

    /// The counter the signals increment (for the control thread).
    pub fn counter(&self) -> Arc<AtomicU32> {
        Arc::clone(&self.count)
    }

    /// Stop requests so far.
    pub fn requests(&self) -> u32 {
        self.count.load(Ordering::Relaxed)
    }
}

impl Drop for StopSignals {
    fn drop(&mut self) {
        self.handle.close();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
