use clap::Parser;

fn main() {
    humain::alloc_tuning::keep_freed_memory();
    let cli = humain::cli::Cli::parse();
    if let Err(e) = humain::cli::run(cli) {
        eprintln!("humain: error: {e}");
        std::process::exit(1);
    }
}
