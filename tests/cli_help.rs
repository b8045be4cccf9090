//! The command line explains itself: every flag of every user and developer command has help
//! text, enum-like flags list their values, the developer tools sit under `dev` (their old
//! top-level names still run, hidden from `--help`), `prior` and `reconstruct` show no refinement
//! flags they cannot use, and the old `--batch` spelling still parses.

use std::process::Command;

fn help(args: &[&str]) -> String {
    let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .args(args)
        .output()
        .unwrap();
    assert!(r.status.success(), "{args:?}: {}", String::from_utf8_lossy(&r.stderr));
    String::from_utf8(r.stdout).unwrap()
}

/// The options (and positionals) of a long `--help` page, and those with no description line
/// under them.
fn undocumented(page: &str) -> (usize, Vec<String>) {
    let lines: Vec<&str> = page.lines().collect();
    let mut seen = 0;
    let mut bad = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        let t = l.trim_start();
        let is_option = l.starts_with("  ") && !l.starts_with("          ") && t.starts_with('-');
        let is_positional = l.starts_with("  <") && t.ends_with('>');
        if !(is_option || is_positional) {
            continue;
        }
        seen += 1;
        let next = lines.get(i + 1).copied().unwrap_or("");
        if !next.starts_with("          ") || next.trim().is_empty() {
            bad.push(t.to_string());
        }
    }
    (seen, bad)
}

#[test]
fn the_help_checker_finds_a_flag_without_help() {
    let page = "Options:\n      --documented <N>\n          What it is\n\n      --bare <X>\n\n  -h, --help\n          Print help\n";
    assert_eq!(undocumented(page), (3, vec!["--bare <X>".to_string()]));
}

const COMMANDS: [&[&str]; 11] = [
    &[],
    &["demo"],
    &["synth"],
    &["reconstruct"],
    &["pair"],
    &["prior"],
    &["info"],
    &["dev", "bench-ops"],
    &["dev", "bench-pair"],
    &["dev", "tune"],
    &["dev", "selftest"],
];

#[test]
fn every_flag_has_help() {
    for cmd in COMMANDS {
        let mut args = cmd.to_vec();
        args.push("--help");
        let page = help(&args);
        let (seen, bad) = undocumented(&page);
        // the global options alone are 8 (7 and --help)
        assert!(
            seen >= 8,
            "`huprior3r {}`: only {seen} options parsed from {page}",
            cmd.join(" ")
        );
        assert!(
            bad.is_empty(),
            "`huprior3r {}` has flags without help: {bad:?}",
            cmd.join(" ")
        );
    }
}

#[test]
fn enum_flags_list_their_values() {
    let rec = help(&["reconstruct", "--help"]);
    for v in [
        "- f32:",
        "- f16:",
        "- colmap:",
        "- nerfstudio:",
        "- glb:",
        "- vulkan:",
        "- dx12:",
        "- lavapipe:",
    ] {
        assert!(rec.contains(v), "reconstruct --help lacks {v}");
    }
    let pair = help(&["pair", "--help"]);
    for v in ["- auto:", "- on:", "- off:"] {
        assert!(pair.contains(v), "pair --help lacks {v}");
    }
    let bench = help(&["dev", "bench-pair", "--help"]);
    assert!(
        bench.contains("dust3r_512_dpt") && bench.contains("monst3r_512_dpt"),
        "{bench}"
    );
}

#[test]
fn developer_tools_are_grouped_apart_and_their_old_names_still_run() {
    let top = help(&["--help"]);
    let commands: Vec<&str> = top
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| !l.is_empty())
        .map(|l| l.split_whitespace().next().unwrap())
        .collect();
    // the user commands first (demo leads), the developer group last, its tools not at the top
    assert_eq!(commands.first(), Some(&"demo"), "{commands:?}");
    assert_eq!(commands[commands.len() - 2..], ["dev", "help"], "{commands:?}");
    for c in ["reconstruct", "pair", "prior", "eval", "info"] {
        assert!(commands.contains(&c), "{c} not listed: {commands:?}");
    }
    let dev = help(&["dev", "--help"]);
    for c in ["bench-ops", "bench-pair", "tune", "selftest"] {
        assert!(!commands.contains(&c), "{c} listed at the top: {commands:?}");
        assert!(dev.contains(&format!("  {c} ")), "dev --help lacks {c}");
        assert!(help(&[c, "--help"]).contains("Usage: huprior3r"), "old name {c}");
    }
}

#[test]
fn commands_show_only_the_flags_they_use() {
    for cmd in ["prior", "reconstruct"] {
        let page = help(&[cmd, "--help"]);
        assert!(!page.contains("--refine"), "{cmd} shows --refine*: {page}");
    }
    assert!(help(&["pair", "--help"]).contains("--refine-area-frac"));
    // one spelling per concept: --batch-size everywhere, the old --batch still accepted
    for cmd in [&["dev", "bench-pair"][..], &["dev", "tune"], &["reconstruct"]] {
        let mut a = cmd.to_vec();
        a.push("--help");
        let page = help(&a);
        assert!(page.contains("--batch-size <N>"), "{cmd:?}");
    }
    let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .args(["dev", "tune", "--batch", "0", "--preset", "dust3r_224_linear"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && e.contains("--batch-size must be at least 1"),
        "{e}"
    );
}

#[test]
fn a_backend_this_build_lacks_is_refused_naming_why() {
    let want = if cfg!(target_os = "macos") { "dx12" } else { "metal" };
    let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .args(["--backend", want, "info"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success(), "{e}");
    assert!(
        e.contains(&format!("backend {want}")) && e.contains("this build for"),
        "{e}"
    );
    let r = Command::new(env!("CARGO_BIN_EXE_huprior3r"))
        .args(["--backend", "directx9", "info"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        r.status.code() == Some(2) && e.contains("vulkan") && e.contains("metal"),
        "{e}"
    );
}
