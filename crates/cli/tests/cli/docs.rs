//! `docs/CLI.md` is the binary's own `--help`, every subcommand's, as markdown: this test
//! renders it from the binary and fails when the checked-in file differs (run it with
//! `GTPCL_UPDATE_DOCS=1` to rewrite the file).

use super::*;

/// The subcommands that a `--help` text lists under `Commands:` (hidden ones are not).
fn subcommands(help: &str) -> Vec<String> {
    help.lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|c| *c != "help")
        .map(str::to_string)
        .collect()
}

fn render(path: &[String], out: &mut String) {
    let mut args: Vec<&str> = path.iter().map(String::as_str).collect();
    args.push("--help");
    let help = ok_at_once(&args);
    let title = if path.is_empty() { "gtpcl".to_string() } else { format!("gtpcl {}", path.join(" ")) };
    out.push_str(&format!("\n## `{title}`\n\n```text\n{}\n```\n", help.trim_end()));
    for c in subcommands(&help) {
        let mut p = path.to_vec();
        p.push(c);
        render(&p, out);
    }
}

#[test]
fn docs_cli_md_is_the_binarys_help() {
    let mut text = String::from(
        "# gtpcl command line\n\nEvery subcommand's `--help`, as the binary prints it. Generated: \
         `GTPCL_UPDATE_DOCS=1 cargo test -p gtpcl --test cli docs_cli_md` rewrites this file, and the \
         same test fails when it is stale.\n",
    );
    render(&[], &mut text);
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../docs/CLI.md");
    if std::env::var_os("GTPCL_UPDATE_DOCS").is_some() {
        std::fs::write(&path, &text).unwrap();
    }
    let old = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        old == text,
        "docs/CLI.md is stale: run `GTPCL_UPDATE_DOCS=1 cargo test -p gtpcl --test cli docs_cli_md` and commit it"
    );
    assert!(text.contains("## `gtpcl dataset split`") && text.contains("## `gtpcl experiment`"), "{text}");
}
