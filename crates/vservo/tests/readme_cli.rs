//! The README and the tour (`docs/tour.md`) as shown: every `$ vservo …` command of a `text`
//! block that is followed by its output is run (through `sh`, so the README's pipes work) in a
//! scratch folder with the repository's `models/`, and what it prints must be what the page
//! shows, line for line. Lines that report wall time (`… s wall`, `ms/frame`, `… in 7.3 s`)
//! are compared with their numbers masked; a line `…` in the page skips to the tail of the
//! output. A page's output starting with `error:` must come with a non-zero exit. Commands
//! shown without output are synopses with placeholders (`DIR`, `[--json]`) and are not run.
//!
//! The one input a shown command needs and no block makes, the README's dataset (named inline:
//! `vservo plan dataset … --out data/traj.parquet`), comes from that inline command. The tour
//! shows the same command with another `--out`, so the tour runs first and its file is copied
//! to the inline path (checked to be the same command; otherwise the inline command is run).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// One shown command and the output the page shows for it.
struct Shown {
    page: &'static str,
    line: usize,
    command: String,
    output: Vec<String>,
}

/// `$ ` commands of the page's `text` blocks with the lines up to the next command, blank line
/// or the block's end; a trailing `   # comment` is the page's, not the shell's.
fn shown(page: &'static str, text: &str) -> Vec<Shown> {
    let mut out: Vec<Shown> = Vec::new();
    let mut in_text = false;
    let mut open: Option<Shown> = None;
    for (i, line) in text.lines().enumerate() {
        if line.starts_with("```") {
            in_text = !in_text && line.trim() == "```text";
            out.extend(open.take());
            continue;
        }
        if !in_text {
            continue;
        }
        if let Some(cmd) = line.strip_prefix("$ ") {
            out.extend(open.take());
            let cmd = cmd.split("   #").next().unwrap().trim_end();
            open = Some(Shown {
                page,
                line: i + 1,
                command: cmd.to_string(),
                output: Vec::new(),
            });
        } else if line.trim().is_empty() {
            out.extend(open.take());
        } else if let Some(s) = open.as_mut() {
            s.output.push(line.to_string());
        }
    }
    out.extend(open);
    out.into_iter().filter(|s| !s.output.is_empty()).collect()
}

/// Numbers of a line that reports wall time, masked.
fn masked(line: &str) -> String {
    let timed = ["s wall", "ms/frame", "ms a frame"]
        .iter()
        .any(|w| line.contains(w))
        || line.contains(" s (rows");
    if !timed {
        return line.to_string();
    }
    let mut s = String::new();
    let mut in_number = false;
    for c in line.chars() {
        if c.is_ascii_digit() || (in_number && c == '.') {
            if !in_number {
                s.push('#');
            }
            in_number = true;
        } else {
            in_number = false;
            s.push(c);
        }
    }
    s
}

fn check(s: &Shown, dir: &Path, bin_dir: &Path) -> Result<(), String> {
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = Command::new("sh")
        .arg("-c")
        .arg(format!("{} 2>&1", s.command))
        .current_dir(dir)
        .env("PATH", path)
        .output()
        .map_err(|e| format!("cannot run sh: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let got: Vec<&str> = text.lines().collect();
    let error = s.output[0].starts_with("error:");
    let mut fail = Vec::new();
    if error == out.status.success() {
        fail.push(format!("exit status {}", out.status));
    }
    let (head, tail) = match s.output.iter().position(|l| l.trim() == "…") {
        Some(k) => (&s.output[..k], &s.output[k + 1..]),
        None => (&s.output[..], &s.output[..0]),
    };
    let at_end = got.len().saturating_sub(tail.len());
    let pairs = head
        .iter()
        .enumerate()
        .chain(tail.iter().enumerate().map(|(k, l)| (at_end + k, l)));
    for (k, want) in pairs {
        let have = got.get(k).copied().unwrap_or("<no line>");
        if masked(have) != masked(want) {
            fail.push(format!("line {}:\n  page: {want}\n  got:  {have}", k + 1));
        }
    }
    if tail.is_empty() && got.len() != head.len() {
        fail.push(format!(
            "{} lines printed, the page shows {}",
            got.len(),
            head.len()
        ));
    }
    if fail.is_empty() {
        return Ok(());
    }
    let shown_lines = if got.len() > 24 {
        let n = got.len();
        [&got[..12], &["…"], &got[n - 12..]].concat().join("\n")
    } else {
        got.join("\n")
    };
    Err(format!(
        "{}:{}: `{}`\n{}\n--- printed:\n{shown_lines}",
        s.page,
        s.line,
        s.command,
        fail.join("\n")
    ))
}

/// `(their --out, our --out)` when `theirs` is the command `ours` but for the value of `--out`.
fn same_but_out<'a>(ours: &'a str, theirs: &'a str) -> Option<(&'a str, &'a str)> {
    let split = |c: &'a str| {
        let words: Vec<&str> = c.split_whitespace().collect();
        let k = words.iter().position(|w| *w == "--out")?;
        let out = *words.get(k + 1)?;
        let rest: Vec<&str> = [&words[..k], &words[k + 2..]].concat();
        Some((rest, out))
    };
    let ((a, ours_out), (b, theirs_out)) = (split(ours)?, split(theirs)?);
    (a == b).then_some((theirs_out, ours_out))
}

#[test]
fn readme_and_tour_commands_print_what_the_pages_show() {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_vservo"));
    let bin_dir = bin.parent().unwrap();
    let root = repo();
    let dir = std::env::temp_dir().join(format!("vservo-readme-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink(root.join("models"), dir.join("models")).unwrap();
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let tour = std::fs::read_to_string(root.join("docs/tour.md")).unwrap();
    let dataset = readme
        .split('`')
        .find(|s| s.starts_with("vservo plan dataset") && s.contains("data/traj.parquet"))
        .expect("the README names the dataset its prediction example reads");
    let (tour_shown, readme_shown) = (shown("docs/tour.md", &tour), shown("README.md", &readme));
    let all = tour_shown.len() + readme_shown.len();
    assert!(all >= 15, "{all} shown commands found");
    let mut failures: Vec<String> = tour_shown
        .iter()
        .filter_map(|s| check(s, &dir, bin_dir).err())
        .collect();
    let made = tour_shown
        .iter()
        .find_map(|s| same_but_out(dataset, &s.command));
    match made {
        Some((theirs, ours)) => {
            let ours = dir.join(ours);
            std::fs::create_dir_all(ours.parent().unwrap()).unwrap();
            std::fs::copy(dir.join(theirs), &ours).unwrap();
        }
        None => {
            let st = Command::new(&bin)
                .args(dataset.split_whitespace().skip(1))
                .current_dir(&dir)
                .output()
                .unwrap();
            assert!(st.status.success(), "{dataset}: {st:?}");
        }
    }
    failures.extend(
        readme_shown
            .iter()
            .filter_map(|s| check(s, &dir, bin_dir).err()),
    );
    std::fs::remove_dir_all(&dir).ok();
    assert!(
        failures.is_empty(),
        "{} of {} shown commands differ from their page:\n\n{}",
        failures.len(),
        all,
        failures.join("\n\n")
    );
}

#[test]
fn the_readme_dataset_is_the_tour_command_but_for_its_out() {
    let ours = "vservo plan dataset --trajectories 1000 --seed 0 --out data/traj.parquet";
    let theirs = "vservo plan dataset --trajectories 1000 --seed 0 --out out/data/t.parquet";
    assert_eq!(
        same_but_out(ours, theirs),
        Some(("out/data/t.parquet", "data/traj.parquet"))
    );
    let other_seed = "vservo plan dataset --trajectories 1000 --seed 1 --out out/t.parquet";
    assert_eq!(same_but_out(ours, other_seed), None);
    assert_eq!(same_but_out(ours, "vservo plan dataset --seed 0"), None);
}

#[test]
fn masking_touches_only_timed_lines() {
    assert_eq!(
        masked("  12.0 s simulated in 4.98 s wall: real-time factor 2.4 (render 6.16 ms/frame)"),
        "  # s simulated in # s wall: real-time factor # (render # ms/frame)"
    );
    assert_eq!(masked("final 0.00, RMS 0.00"), "final 0.00, RMS 0.00");
}
