use clap::Parser;

/// A reader that stops early (`humain infer | head -3`) ends the process quietly, as it does
/// `cat`: Rust's runtime ignores SIGPIPE, which turns the write into an error that
/// `println!` panics on. With the default action back, the kernel ends the process at the
/// write instead.
fn die_quietly_on_a_closed_pipe() {
    #[cfg(target_os = "linux")]
    {
        // From <signal.h> on Linux (every architecture we build for).
        const SIGPIPE: i32 = 13;
        const SIG_DFL: usize = 0;
        extern "C" {
            fn signal(sig: i32, handler: usize) -> usize;
        }
        // SAFETY: restores a signal's default disposition before any thread starts; no
        // handler of ours runs.
        unsafe {
            signal(SIGPIPE, SIG_DFL);
        }
    }
}

fn main() {
    die_quietly_on_a_closed_pipe();
    humain::alloc_tuning::keep_freed_memory();
    let cli = humain::cli::Cli::parse();
    if let Err(e) = humain::cli::run(cli) {
        eprintln!("humain: error: {e}");
        std::process::exit(1);
    }
}
