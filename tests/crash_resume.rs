//! The output folder as a transaction, tested with real SIGKILLs: a child `huprior3r reconstruct`
//! is killed (by its pid) at named points (after some pairs are cached, after staging, half-way
//! through publishing over an earlier run's result, just before the commit) and at seeded random
//! times; at each kill the folder either holds a consistent finished result
//! (`summary.json` and exactly the files it lists, with their checksums) or none; a re-run then
//! finishes and its outputs are byte-identical to an uninterrupted run's, with no lock, staging
//! folder or temp file left. Also: a second run into a locked folder fails at once naming the
//! holder's pid, a dead holder's lock is taken over, and a smaller run into a bigger run's
//! folder leaves none of the bigger run's files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use sha2::{Digest, Sha256};
mod common;
use common::{reconstruct_command, result_files, scratch, write_frames};

fn command(frames: &Path, out: &Path) -> Command {
    let mut c = reconstruct_command(frames, out);
    c.env("HUPRIOR3R_NO_AUTOTUNE", "1")
        .args(["--graph", "complete", "--align-iters", "5", "--quiet"]);
    c
}

fn run_ok(frames: &Path, out: &Path) {
    let r = command(frames, out).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

/// A child paused at `point` (the `HUPRIOR3R_PAUSE_AT` hook), once it is there.
fn spawn_paused(frames: &Path, out: &Path, point: &str, marker: &Path) -> Child {
    common::spawn_paused(command(frames, out), point, marker)
}

/// SIGKILLs the child (`Child::kill` sends SIGKILL to its pid); whether the signal ended it (a
/// child that exited on its own just before is reaped as it is).
fn sigkill(mut child: Child) -> bool {
    child.kill().unwrap();
    let s = child.wait().unwrap();
    use std::os::unix::process::ExitStatusExt;
    assert!(s.signal() == Some(libc::SIGKILL) || s.success(), "{s}");
    s.signal() == Some(libc::SIGKILL)
}

/// A reader's view: `Some(files)` when the folder holds a committed result, which must then be
/// exactly the files `summary.json` lists with those checksums; `None` when it holds none.
fn committed(out: &Path) -> Option<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(out.join("summary.json")).ok()?;
    let s: serde_json::Value = serde_json::from_str(&text).expect("summary.json parses");
    let listed: BTreeMap<String, String> = s["files"]
        .as_object()
        .expect("summary.json lists its files")
        .iter()
        .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_string()))
        .collect();
    let present = result_files(out);
    let names: Vec<&String> = present.keys().filter(|n| n.as_str() != ".lock").collect();
    assert_eq!(
        names,
        listed.keys().collect::<Vec<_>>(),
        "the committed folder holds other files than summary.json lists"
    );
    for (n, d) in &listed {
        let got: String = Sha256::digest(&present[n]).iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(&got, d, "{n} does not match its checksum in summary.json");
    }
    Some(listed)
}

fn no_leftovers(out: &Path) {
    for d in [out.to_path_buf(), out.join("cache")] {
        for e in std::fs::read_dir(&d).unwrap() {
            let n = e.unwrap().file_name().to_string_lossy().to_string();
            assert!(
                n != ".lock" && !n.starts_with(".partial-") && !n.contains(".tmp-"),
                "{} left in {}",
                n,
                d.display()
            );
        }
    }
}

struct Setup {
    dir: PathBuf,
    frames: PathBuf,
    /// An uninterrupted run's results and manifest.
    want: BTreeMap<String, Vec<u8>>,
    want_manifest: BTreeMap<String, String>,
}

/// The frames and an uninterrupted run's results, made once for all the tests; each test works
/// in its own folder `name` under the shared one.
fn setup(name: &str) -> (&'static Setup, PathBuf) {
    static SETUP: std::sync::OnceLock<Setup> = std::sync::OnceLock::new();
    let s = SETUP.get_or_init(|| {
        let dir = scratch("crash", "shared");
        let frames = dir.join("frames");
        std::fs::create_dir_all(&frames).unwrap();
        write_frames(&frames, 4, (64, 48));
        let reference = dir.join("reference");
        run_ok(&frames, &reference);
        let want_manifest = committed(&reference).expect("the reference run commits");
        let want = result_files(&reference);
        Setup {
            dir,
            frames,
            want,
            want_manifest,
        }
    });
    let own = s.dir.join(name);
    let _ = std::fs::remove_dir_all(&own);
    std::fs::create_dir_all(&own).unwrap();
    (s, own)
}

#[test]
fn kills_at_every_stage_then_a_rerun_gives_the_uninterrupted_bytes() {
    let (s, dir) = setup("points");
    let marker = dir.join("paused");
    // a fresh folder shows no result at any kill; the points are those of the pause hook
    let points = ["cached-7", "before-commit"];
    for (k, point) in points.iter().enumerate() {
        let out = dir.join(format!("out_{k}"));
        assert!(sigkill(spawn_paused(&s.frames, &out, point, &marker)));
        assert!(
            committed(&out).is_none(),
            "{point}: a fresh folder shows a result after the kill"
        );
        assert!(
            out.join(".lock").exists(),
            "{point}: the killed run's lock stays behind"
        );
        run_ok(&s.frames, &out);
        assert_eq!(committed(&out).as_ref(), Some(&s.want_manifest), "{point}");
        assert!(result_files(&out) == s.want, "{point}: the resumed outputs differ");
        no_leftovers(&out);
        eprintln!("killed at {point}: re-run byte-identical");
    }
    // Kills over an earlier finished run (of 6 frames, so it has files the 4-frame run does
    // not write): before the old marker goes the old result is still whole; after it, none is
    // shown; the re-run leaves exactly the 4-frame result.
    let six = dir.join("frames6");
    std::fs::create_dir_all(&six).unwrap();
    write_frames(&six, 6, (64, 48));
    for point in ["staged", "half-published", "before-commit"] {
        let out = dir.join(format!("over_{point}"));
        run_ok(&six, &out);
        let old = committed(&out).unwrap();
        assert!(old.contains_key("depth_0005.npy"));
        assert!(sigkill(spawn_paused(&s.frames, &out, point, &marker)));
        match committed(&out) {
            Some(m) => assert!(point == "staged" && m == old, "{point}: a mixed result is visible"),
            None => assert!(point != "staged", "staged: the old result vanished before the commit"),
        }
        run_ok(&s.frames, &out);
        assert_eq!(committed(&out).as_ref(), Some(&s.want_manifest), "over {point}");
        assert!(result_files(&out) == s.want, "over {point}: outputs differ");
        no_leftovers(&out);
        eprintln!("killed at {point} over a 6-frame result: re-run byte-identical, no stale file");
    }
}

#[test]
fn kills_at_random_times_then_a_rerun_gives_the_uninterrupted_bytes() {
    let (s, dir) = setup("random");
    let mut rng = huprior3r_core::Rng::new(15);
    // kill within the time a whole run takes here (measured now, under the same load)
    let t = Instant::now();
    run_ok(&s.frames, &dir.join("timed"));
    let whole_ms = t.elapsed().as_millis() as usize;
    eprintln!("an uninterrupted run: {whole_ms} ms");
    for k in 0..3 {
        let out = dir.join(format!("out_{k}"));
        for _ in 0..2 {
            // start-up (device, model, the first pair's graph compile) is ~85 % of a run here:
            // the kills land in its last part and among the pairs, the alignment and the publishing
            let delay = Duration::from_millis((whole_ms * (70 + rng.below(40)) / 100) as u64);
            let mut child = command(&s.frames, &out)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
            std::thread::sleep(delay);
            let finished = child.try_wait().unwrap().is_some() || !sigkill(child);
            let shown = committed(&out);
            if let Some(m) = &shown {
                assert_eq!(m, &s.want_manifest, "after a kill at {delay:?}");
            }
            let cached = std::fs::read_dir(out.join("cache")).map(|d| d.count()).unwrap_or(0);
            eprintln!(
                "folder {k}: kill after {delay:?} (finished first: {finished}; {cached} of 12 pairs cached, result shown: {})",
                shown.is_some()
            );
        }
        run_ok(&s.frames, &out);
        assert_eq!(committed(&out).as_ref(), Some(&s.want_manifest));
        assert!(result_files(&out) == s.want, "folder {k}: outputs differ");
        no_leftovers(&out);
    }
}

#[test]
fn a_locked_folder_refuses_a_second_run_and_a_dead_holder_is_taken_over() {
    let (s, dir) = setup("lock");
    let out = dir.join("out");
    let marker = dir.join("paused");
    let holder = spawn_paused(&s.frames, &out, "cached-2", &marker);
    let pid = holder.id();
    let t = Instant::now();
    let r = command(&s.frames, &out).output().unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success(), "a second run into a locked folder succeeded");
    assert!(
        err.contains("in use by another run") && err.contains(&format!("pid {pid}")),
        "{err}"
    );
    eprintln!(
        "second run refused in {:.2} s: {}",
        t.elapsed().as_secs_f64(),
        err.trim()
    );
    assert!(sigkill(holder));
    // the dead holder's lock and staging are taken over and cleaned
    std::fs::create_dir_all(out.join(format!(".partial-{pid}"))).unwrap();
    std::fs::write(out.join(format!(".partial-{pid}/depth_0000.npy")), b"half").unwrap();
    std::fs::write(
        out.join(format!("cache/.pair_00000_00003.safetensors.tmp-{pid}")),
        b"half",
    )
    .unwrap();
    run_ok(&s.frames, &out);
    assert!(result_files(&out) == s.want);
    no_leftovers(&out);
}

/// 8 frames then 4 into one folder: the 4-frame run's folder holds only its own files.
#[test]
fn a_smaller_run_removes_the_bigger_runs_outputs() {
    let (s, dir) = setup("stale");
    let eight = dir.join("frames8");
    std::fs::create_dir_all(&eight).unwrap();
    write_frames(&eight, 8, (64, 48));
    let out = dir.join("out");
    run_ok(&eight, &out);
    assert!(out.join("depth_0007.npy").is_file());
    // a user's own file beside the results is not ours to remove
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    run_ok(&s.frames, &out);
    let mut got = result_files(&out);
    assert_eq!(got.remove("notes.txt").as_deref(), Some(&b"mine"[..]));
    assert!(got == s.want, "files: {:?}", got.keys().collect::<Vec<_>>());
    let tum = std::fs::read_to_string(out.join("poses_tum.txt")).unwrap();
    assert_eq!(tum.lines().count(), 4);
}
