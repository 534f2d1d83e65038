//! The README's and the user guide's examples run as they are written.
//!
//! Every ```` ```console ```` block of `README.md` and `docs/*.md` is run with trycmd, one
//! scratch folder per page (`target/doc-examples/<page>.in/`, holding links to the
//! repository's `sample_sequences/` and `assets/`, with `../shared` reaching the shared
//! recordings): each `$ kpa …` line runs the `kpa` built for the tests, and what it prints
//! (standard output and error together) must match the lines below it, where `[..]` stands
//! for any text within a line and `...` for any lines. `cargo run --release --` in an
//! example is the same `kpa`. A renamed flag, a changed message or a changed count fails
//! here.
//!
//! An example is only worth as much as the check that it runs: a `kpa` command line in any
//! other block must be a synopsis (with `[`, `|` or an ellipsis), or, in a
//! ```` ```console,ignore ```` block, a command that opens the window.

use std::fs;
use std::path::{Path, PathBuf};

mod common;

/// `cargo run --release --` in an example stands for the `kpa` binary.
const CARGO_RUN: &str = "cargo run --release -- ";

/// The README and every page of the guide.
fn pages(root: &Path) -> Vec<PathBuf> {
    let mut pages = vec![root.join("README.md")];
    let mut docs: Vec<PathBuf> = fs::read_dir(root.join("docs"))
        .expect("docs/ exists")
        .map(|entry| entry.expect("docs/ lists").path())
        .filter(|path| path.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    pages.extend(docs);
    pages
}

/// One fenced block of a page: its info string, its indentation, its first line (1-based)
/// and its lines.
struct Fence {
    info: String,
    indent: String,
    line: usize,
    lines: Vec<String>,
}

fn fences(text: &str) -> Vec<Fence> {
    let mut fences = Vec::new();
    let mut open: Option<(String, String, Fence)> = None;
    for (index, line) in text.lines().enumerate() {
        let trimmed = line.trim_start();
        match &mut open {
            None => {
                if let Some(rest) = trimmed.strip_prefix("```") {
                    let ticks = "```".to_owned()
                        + &"`".repeat(rest.len() - rest.trim_start_matches('`').len());
                    let indent = line[..line.len() - trimmed.len()].to_owned();
                    let info = rest.trim_start_matches('`').trim().to_owned();
                    open = Some((
                        ticks,
                        indent.clone(),
                        Fence {
                            info,
                            indent,
                            line: index + 1,
                            lines: Vec::new(),
                        },
                    ));
                }
            }
            Some((ticks, indent, fence)) => {
                if trimmed.starts_with(ticks.as_str())
                    && trimmed.trim_start_matches('`').trim().is_empty()
                {
                    let (_, _, fence) = open.take().expect("a fence is open");
                    fences.push(fence);
                } else {
                    fence.lines.push(
                        line.strip_prefix(indent.as_str())
                            .unwrap_or(line)
                            .to_owned(),
                    );
                }
            }
        }
    }
    assert!(open.is_none(), "a fenced block is never closed");
    fences
}

/// Whether a command line (without its `$ `) runs kpa.
fn runs_kpa(command: &str) -> bool {
    command.starts_with("kpa ") || command == "kpa" || command.starts_with(CARGO_RUN)
}

/// Whether `kpa ARGS` opens the window rather than running a subcommand.
fn opens_window(command: &str) -> bool {
    let command = command.strip_prefix(CARGO_RUN).map_or(command, |rest| rest);
    let args: Vec<&str> = command
        .split_whitespace()
        .skip_while(|a| *a == "kpa")
        .collect();
    // The subcommands as the binary's own argument parser knows them (and clap's `help`).
    let cli = <kpa::cli::Cli as clap::CommandFactory>::command();
    let subcommands: Vec<&str> = cli
        .get_subcommands()
        .map(clap::Command::get_name)
        .chain(["help"])
        .collect();
    !args
        .iter()
        .any(|a| subcommands.contains(a) || a.starts_with("--export"))
}

/// Problems with how a page's examples are written: a kpa command the tests would not run.
fn unrun_examples(page: &Path, text: &str) -> Vec<String> {
    let mut problems = Vec::new();
    for fence in fences(text) {
        let mut kinds = fence.info.split(',').map(str::trim);
        let language = kinds.next().unwrap_or_default();
        let ignored = kinds.any(|k| k == "ignore");
        if language == "console"
            && !ignored
            && fence.lines.last().is_some_and(|l| !l.trim().is_empty())
        {
            problems.push(format!(
                "{}:{}: end the ```console block with an empty line: trycmd takes the block's last line break as the output's",
                page.display(),
                fence.line
            ));
        }
        if language == "console" && !fence.indent.is_empty() {
            problems.push(format!(
                "{}:{}: an indented ```console block is not run by trycmd: start it at the margin",
                page.display(),
                fence.line
            ));
        }
        for (offset, line) in fence.lines.iter().enumerate() {
            let at = format!("{}:{}", page.display(), fence.line + 1 + offset);
            let command = line.trim_start();
            match (language, ignored) {
                ("console", false) => {
                    if let Some(command) = command.strip_prefix("$ ")
                        && !runs_kpa(command)
                    {
                        problems.push(format!(
                            "{at}: `{command}` is not kpa: the tests run only kpa (put other commands in a ```sh block)"
                        ));
                    }
                }
                ("console", true) => {
                    if let Some(command) = command.strip_prefix("$ ")
                        && !(runs_kpa(command) && opens_window(command))
                    {
                        problems.push(format!(
                            "{at}: `{command}` is left out of the tests: only commands that open the window may be (```console,ignore)"
                        ));
                    }
                }
                _ => {
                    let is_synopsis = ['[', '|', '…'].iter().any(|c| command.contains(*c))
                        || command.contains("...");
                    if runs_kpa(command) && !is_synopsis {
                        problems.push(format!(
                            "{at}: `{command}` is a kpa example the tests do not run: put it in a ```console block"
                        ));
                    }
                }
            }
        }
    }
    problems
}

/// `page` with `cargo run --release --` written as `kpa`, for trycmd.
fn as_trycmd(text: &str) -> String {
    text.replace(&format!("$ {CARGO_RUN}"), "$ kpa ")
}

#[cfg(unix)]
fn link(target: &Path, link: &Path) {
    std::os::unix::fs::symlink(target, link).expect("the scratch folder takes links");
}

#[test]
fn every_kpa_example_is_run() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let problems: Vec<String> = pages(root)
        .iter()
        .flat_map(|page| unrun_examples(page, &fs::read_to_string(page).expect("page reads")))
        .collect();
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_checker_finds_unrun_examples() {
    let page = Path::new("page.md");
    let text = "```sh\nkpa info SEQ_DIR\n```\n\n```console\n$ ls\n```\n\n```console,ignore\n$ kpa synth x\n$ kpa sample\n```\n\n```text\nkpa export SEQ... [--out DIR]\n```\n";
    let problems = unrun_examples(page, text);
    let places: Vec<&str> = problems
        .iter()
        .map(|p| p.split(' ').next().unwrap_or_default())
        .collect();
    // The sh example, the console block without its closing empty line, the command that
    // is not kpa, and the ignored command that does not open the window.
    assert_eq!(
        places,
        ["page.md:2:", "page.md:5:", "page.md:6:", "page.md:10:"],
        "{problems:#?}"
    );
}

#[cfg(unix)]
#[test]
fn examples_print_what_the_docs_say() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scratch = root.join("target/doc-examples");
    if scratch.exists() {
        fs::remove_dir_all(&scratch).expect("the old scratch folder can be removed");
    }
    fs::create_dir_all(&scratch).expect("the scratch folder can be made");
    let shared = root.join("../shared");
    let have_shared = common::shared_data("").is_some();
    if have_shared {
        link(&shared, &scratch.join("shared"));
    }
    let cases = trycmd::TestCases::new();
    cases
        .register_bin("kpa", trycmd::cargo::cargo_bin!("kpa"))
        // A settings folder of the tests' own, so that the user's classes stay out.
        .env(
            "KPA_CONFIG_DIR",
            scratch.join("settings").display().to_string(),
        )
        .env("RAYON_NUM_THREADS", "2");
    for page in pages(root) {
        let text = fs::read_to_string(&page).expect("page reads");
        if !text.contains("```console\n") {
            continue;
        }
        if text.contains("../shared/") && !have_shared {
            continue;
        }
        let stem = page
            .file_stem()
            .expect("a page has a name")
            .to_string_lossy()
            .into_owned();
        let cwd = scratch.join(format!("{stem}.in"));
        fs::create_dir_all(&cwd).expect("a page's scratch folder can be made");
        link(
            &root.join("sample_sequences"),
            &cwd.join("sample_sequences"),
        );
        link(&root.join("assets"), &cwd.join("assets"));
        let copy = scratch.join(format!("{stem}.md"));
        fs::write(&copy, as_trycmd(&text)).expect("the scratch folder takes the page");
        cases.case(copy);
    }
    cases.run();
}
