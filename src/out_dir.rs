//! The output folder as a transaction: one run at a time holds `OUT/.lock` (its pid and the
//! process's start time, so a lock left by a dead run, or by a pid since reused, is taken over),
//! leftovers of dead runs (`.partial-<pid>` staging folders, `.<name>.tmp-<pid>` files) are
//! cleaned when the lock is taken, and [`publish`] moves a staged set of files in with
//! `summary.json` as the commit marker: it is removed first, the new files and the removal of an
//! earlier run's stale files come next, and the new `summary.json`, which lists every file with
//! its SHA-256, is renamed in last. A reader that finds `summary.json` finds exactly the files it
//! lists; a folder without it holds no finished result (a re-run completes it).

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::error::{Error, Result};
use crate::outputs::FileWriter;

/// The lock file's name in the output folder.
pub const LOCK_NAME: &str = ".lock";
/// The commit marker's name.
pub const COMMIT_NAME: &str = "summary.json";

/// The state (field 3: `R`, `S`, `Z` for a zombie, `X` dead, …) and start time in clock ticks
/// since boot (field 22) of process `pid` from `/proc/<pid>/stat`; `None` when the process does
/// not exist (or /proc is unavailable).
fn proc_stat(pid: u32) -> Option<(char, u64)> {
    let s = fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // the command name (field 2) is parenthesised and may hold spaces: fields follow the last ')'
    let mut rest = s[s.rfind(')')? + 1..].split_whitespace();
    let state = rest.next()?.chars().next()?;
    Some((state, rest.nth(18)?.parse().ok()?))
}

/// The start time of process `pid` (see [`proc_stat`]).
fn start_time(pid: u32) -> Option<u64> {
    proc_stat(pid).map(|(_, t)| t)
}

/// Whether a process with `pid` and (when recorded) this start time is running. A zombie (exited,
/// not yet reaped by its parent) holds nothing: a killed run's lock is free at once, not only once
/// its parent (a shell, a Ray raylet) gets round to reaping it.
fn alive(pid: u32, started: Option<u64>) -> bool {
    if pid == 0 {
        return false;
    }
    match proc_stat(pid) {
        Some(('Z' | 'X', _)) => false,
        Some((_, t)) => started.is_none_or(|s| s == t),
        // no /proc entry: ask the kernel
        None => pid_exists(pid),
    }
}

/// Whether the OS has a process `pid` (EPERM: it exists, owned by someone else).
#[cfg(unix)]
fn pid_exists(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence and permission.
    let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Whether the OS has a running process `pid`: one that can be opened and has not exited.
#[cfg(windows)]
fn pid_exists(pid: u32) -> bool {
    use windows_sys::Win32::Foundation::{CloseHandle, STILL_ACTIVE};
    use windows_sys::Win32::System::Threading::{GetExitCodeProcess, OpenProcess, PROCESS_QUERY_LIMITED_INFORMATION};
    // SAFETY: a plain query on a handle we open and close here.
    unsafe {
        let h = OpenProcess(PROCESS_QUERY_LIMITED_INFORMATION, 0, pid);
        if h.is_null() {
            // access denied means it exists; any other failure (no such process) that it does not
            return std::io::Error::last_os_error().raw_os_error() == Some(5);
        }
        let mut code = 0u32;
        let ok = GetExitCodeProcess(h, &mut code) != 0;
        CloseHandle(h);
        ok && code == STILL_ACTIVE as u32
    }
}

/// Elsewhere there is no portable check: a lock's process is taken to be alive, so a dead run's
/// lock is never taken over (the error names the lock file to delete).
#[cfg(not(any(unix, windows)))]
fn pid_exists(_pid: u32) -> bool {
    true
}

static PAUSE: std::sync::OnceLock<(String, PathBuf)> = std::sync::OnceLock::new();

/// Test hook (the CLI sets it from `HUPRIOR3R_PAUSE_AT` / `HUPRIOR3R_PAUSE_FILE`): at the named
/// point the job creates `file` and sleeps, so a test can SIGKILL it exactly there. Points:
/// `cached-N` (after the N-th computed pair is cached), `window-N` (after window N of a windowed
/// alignment is cached), `staged`, `uncommitted`,
/// `half-published`, `before-commit`.
pub fn set_pause_point(point: String, file: PathBuf) {
    let _ = PAUSE.set((point, file));
}

pub(crate) fn pause_point(point: &str) {
    if let Some((p, file)) = PAUSE.get() {
        if p == point {
            let _ = fs::write(file, point);
            std::thread::sleep(std::time::Duration::from_secs(120));
        }
    }
}

/// The held lock of an output folder, released (the file removed) when dropped.
pub struct OutputLock {
    path: PathBuf,
}

/// The live run that holds `dir`'s lock, if one does: `(pid, lock file)`.
fn holder(dir: &Path) -> Option<(u32, PathBuf)> {
    let path = dir.join(LOCK_NAME);
    let text = fs::read_to_string(&path).ok()?;
    let mut it = text.split_whitespace();
    let pid: u32 = it.next().and_then(|p| p.parse().ok()).unwrap_or(0);
    let started: Option<u64> = it.next().and_then(|p| p.parse().ok()).filter(|&t| t != 0);
    (pid != std::process::id() && alive(pid, started)).then_some((pid, path))
}

fn in_use(dir: &Path, pid: u32, lock: &Path) -> Error {
    Error::input(
        dir.display().to_string(),
        format!(
            "output folder is in use by another run (pid {pid}, lock file {}); wait for it or use another -o",
            lock.display()
        ),
    )
}

/// Fails, naming the holder's pid, when a live run holds `dir`'s lock; writes nothing. A job
/// calls it first, so a second run into a busy folder fails before reading its inputs (the lock
/// itself is taken later, by [`OutputLock::acquire`]).
pub fn check_not_locked(dir: &Path) -> Result<()> {
    match holder(dir) {
        Some((pid, lock)) => Err(in_use(dir, pid, &lock)),
        None => Ok(()),
    }
}

impl OutputLock {
    /// Creates `dir` if needed and takes its lock: fails at once, naming the holder's pid, when
    /// a live run holds it; takes over a lock whose run is gone. Then removes the staging folders
    /// and temp files runs that are gone left behind.
    pub fn acquire(dir: &Path) -> Result<OutputLock> {
        fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let path = dir.join(LOCK_NAME);
        let me = std::process::id();
        let mine = format!("{me} {}\n", start_time(me).unwrap_or(0));
        for _ in 0..3 {
            match fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    f.write_all(mine.as_bytes()).map_err(|e| Error::io(&path, e))?;
                    let lock = OutputLock { path };
                    clean_leftovers(dir)?;
                    return Ok(lock);
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    if let Some((pid, lock)) = holder(dir) {
                        return Err(in_use(dir, pid, &lock));
                    }
                    let text = fs::read_to_string(&path).unwrap_or_default();
                    let pid = text.split_whitespace().next().unwrap_or("?").to_string();
                    log::warn!(
                        "{}: taking over the lock of a run that is gone (pid {pid})",
                        dir.display()
                    );
                    // a half-written lock (empty) counts as gone too; a racing taker is caught
                    // by create_new on the next round
                    let _ = fs::remove_file(&path);
                }
                Err(e) => return Err(Error::io(&path, e)),
            }
        }
        Err(Error::input(
            dir.display().to_string(),
            "could not take the output folder's lock (another run keeps taking it)",
        ))
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

/// Removes `.partial-<pid>` folders and `.<name>.tmp-<pid>` files of `dir` and `dir/cache`
/// whose pid is not this process (only the lock holder writes there, so they are a dead run's).
fn clean_leftovers(dir: &Path) -> Result<()> {
    let me = std::process::id().to_string();
    for d in [dir.to_path_buf(), dir.join("cache")] {
        let Ok(rd) = fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            let pid = name.strip_prefix(".partial-").or_else(|| {
                name.rsplit_once(".tmp-")
                    .filter(|_| name.starts_with('.'))
                    .map(|(_, p)| p)
            });
            if let Some(pid) = pid {
                if pid != me {
                    let p = e.path();
                    log::info!("removing {} left by an interrupted run", p.display());
                    let r = if p.is_dir() {
                        fs::remove_dir_all(&p)
                    } else {
                        fs::remove_file(&p)
                    };
                    r.map_err(|e| Error::io(&p, e))?;
                }
            }
        }
    }
    Ok(())
}

/// SHA-256 of a file, hex.
fn sha256_hex(path: &Path) -> Result<String> {
    let bytes = fs::read(path).map_err(|e| Error::io(path, e))?;
    Ok(crate::pair_cache::hex(&Sha256::digest(&bytes)))
}

/// Publishes a run's files into `dir` (whose lock the caller holds), all or nothing, with
/// `summary.json` as the commit marker (see the module docs).
///
/// `files` are staged in `dir/.partial-<pid>/`; `summary(manifest)` then gives the commit
/// marker's text from the `[(name, sha256)]` of every staged file. `stale(name)` says whether a
/// file of `dir` is an output of an earlier run (removed unless this run writes it again); the
/// files the old `summary.json` lists count as stale too.
pub fn publish(
    dir: &Path,
    files: Vec<(String, FileWriter<'_>)>,
    summary: impl FnOnce(&[(String, String)]) -> Result<String>,
    stale: impl Fn(&str) -> bool,
) -> Result<()> {
    let staging = dir.join(format!(".partial-{}", std::process::id()));
    let _ = fs::remove_dir_all(&staging);
    fs::create_dir_all(&staging).map_err(|e| Error::io(&staging, e))?;
    let result = (|| {
        let mut manifest = Vec::with_capacity(files.len());
        for (name, write) in files {
            if name == COMMIT_NAME || name.contains('/') || name.starts_with('.') {
                return Err(Error::output(&dir.join(&name), "not a publishable output name"));
            }
            let target = staging.join(&name);
            write(&target)?;
            if !target.is_file() {
                return Err(Error::output(&target, "the writer did not create it"));
            }
            manifest.push((name.clone(), sha256_hex(&target)?));
        }
        let text = summary(&manifest)?;
        let marker = staging.join(COMMIT_NAME);
        fs::write(&marker, text.as_bytes()).map_err(|e| Error::io(&marker, e))?;
        pause_point("staged");
        // Uncommit: from here until the new marker is in, the folder holds no finished result.
        let old_marker = dir.join(COMMIT_NAME);
        let old_listed = listed_files(&old_marker);
        match fs::remove_file(&old_marker) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(Error::io(&old_marker, e)),
        }
        pause_point("uncommitted");
        let new: std::collections::HashSet<&str> = manifest.iter().map(|(n, _)| n.as_str()).collect();
        let rd = fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            let is_file = e.file_type().map(|t| t.is_file()).unwrap_or(false);
            if is_file && !new.contains(name.as_str()) && (stale(&name) || old_listed.contains(&name)) {
                let p = e.path();
                fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
            }
        }
        for (k, (name, _)) in manifest.iter().enumerate() {
            let dest = dir.join(name);
            fs::rename(staging.join(name), &dest).map_err(|e| Error::io(&dest, e))?;
            if k == manifest.len() / 2 {
                pause_point("half-published");
            }
        }
        pause_point("before-commit");
        fs::rename(&marker, &old_marker).map_err(|e| Error::io(&old_marker, e))?;
        Ok(())
    })();
    let _ = fs::remove_dir_all(&staging);
    result
}

/// The file names an existing commit marker lists under `files` (empty when it is missing or
/// does not parse).
fn listed_files(marker: &Path) -> std::collections::HashSet<String> {
    let Ok(text) = fs::read_to_string(marker) else {
        return Default::default();
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return Default::default();
    };
    v.get("files")
        .and_then(|f| f.as_object())
        .map(|o| {
            o.keys()
                .filter(|k| !k.contains('/') && !k.starts_with('.') && k.as_str() != COMMIT_NAME)
                .cloned()
                .collect()
        })
        .unwrap_or_default()
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    #[test]
    fn a_zombie_holds_no_lock() {
        let me = std::process::id();
        assert!(alive(me, start_time(me)));
        // a child that has exited but is not reaped yet: a zombie until `wait`
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        let t0 = std::time::Instant::now();
        while proc_stat(pid).map(|(s, _)| s) != Some('Z') {
            assert!(
                t0.elapsed() < std::time::Duration::from_secs(10),
                "the child did not exit"
            );
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!(pid_exists(pid), "the kernel still has the zombie");
        assert!(!alive(pid, None));
        child.wait().unwrap();
        assert!(!alive(pid, None));
    }
}
