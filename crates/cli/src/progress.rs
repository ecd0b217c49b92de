//! Progress bars (on a terminal only; hidden with `--quiet` or when stderr is piped) and a clean stop
//! on Ctrl-C / SIGTERM: long runs poll [`interrupted`] and write what they have.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);
static HANDLER: OnceLock<()> = OnceLock::new();

/// Installs the Ctrl-C / SIGTERM handler (once): the first signal asks runs to stop and write their
/// results; a second one exits at once.
pub fn install_stop_handler() {
    HANDLER.get_or_init(|| {
        let _ = ctrlc::set_handler(|| {
            if STOP.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
            eprintln!("\ninterrupted: finishing the current step and writing what was computed (again to abort)");
        });
    });
}

/// Whether a stop was requested.
pub fn interrupted() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// A progress bar of `len` units with `unit` in its label, drawn only on a terminal.
pub fn bar(len: u64, quiet: bool, prefix: &str, unit: &str) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::hidden());
    }
    let pb = ProgressBar::new(len);
    let tpl = format!("{{prefix}} [{{bar:40}}] {{pos}}/{{len}} {unit} {{msg}} ({{elapsed}}, eta {{eta}})");
    pb.set_style(ProgressStyle::with_template(&tpl).unwrap_or_else(|_| ProgressStyle::default_bar()));
    pb.set_prefix(prefix.to_string());
    pb
}

/// A spinner with a message, drawn only on a terminal (for work of unknown length).
pub fn spinner(quiet: bool, prefix: &str) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new_spinner();
    pb.set_style(
        ProgressStyle::with_template("{prefix} {spinner} {msg} ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    pb.set_prefix(prefix.to_string());
    pb.enable_steady_tick(std::time::Duration::from_millis(200));
    pb
}

/// Whether progress should be printed as plain lines (not a terminal, not quiet): never; piped runs
/// stay quiet apart from their final summary.
pub fn rayon_pool(threads: Option<usize>) -> anyhow::Result<rayon::ThreadPool> {
    let n = threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    if n == 0 {
        anyhow::bail!("--threads must be at least 1");
    }
    Ok(rayon::ThreadPoolBuilder::new().num_threads(n).build()?)
}

/// Sizes rayon's global pool (for runs that must stay on the calling thread, e.g. holding iceoryx2 ports,
/// which are not `Send`); returns the thread count. Only the first call in a process sizes it.
pub fn global_pool(threads: Option<usize>) -> anyhow::Result<usize> {
    let n = threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    if n == 0 {
        anyhow::bail!("--threads must be at least 1");
    }
    let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    Ok(rayon::current_num_threads())
}
