//! `gtpcl`: grasp detection with GT-PCL. A thin binary: parse arguments, resolve them
//! into settings, call one library function per subcommand, print the result.
#![allow(clippy::print_stdout, clippy::print_stderr)] // the one crate that prints

mod args;
mod cmd;
mod eta;
mod memory;
mod progress;

use clap::Parser;

fn main() {
    memory::keep_freed_memory();
    let cli = args::Cli::parse();
    if let Err(e) = cmd::run(cli) {
        eprintln!("error: {e}");
        for cause in e.chain().skip(1) {
            eprintln!("  caused by: {cause}");
        }
        std::process::exit(1);
    }
}
