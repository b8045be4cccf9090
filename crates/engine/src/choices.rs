//! The kernel-variant choices of a device and their on-disk cache (see `crate::tune` for how
//! they are measured). Kept apart from the measuring code so the op contract (`kernel`) and the
//! device can name these types without importing the graph.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// First line of a tuning-cache file.
const MAGIC: &str = "huprior3r-tuning 1";

/// What an op offers the tuner: its key and the names of its candidate variants.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Tunable {
    /// Names the op and every shape the variants' speed depends on, e.g.
    /// `matmul_texture/f16/m1152k1024n3072`.
    pub key: String,
    /// Candidate variant names (the default first).
    pub candidates: Vec<&'static str>,
}

/// One measured choice: the variant kept, and every candidate's time.
#[derive(Clone, Debug, PartialEq)]
pub struct Choice {
    /// The fastest candidate.
    pub variant: String,
    /// (candidate, best wall milliseconds of one run).
    pub times: Vec<(String, f64)>,
}

/// The choices of one device, by [`Tunable::key`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Choices {
    /// The [`device_key`] these were measured on.
    pub device: String,
    /// Choices by key.
    pub map: BTreeMap<String, Choice>,
}

/// What a tuning cache is keyed by: adapter, driver, backend, the CPU model and its vector
/// extensions (lavapipe's speed follows the CPU), the kernel tuning and the engine version.
pub fn device_key(info: &wgpu::AdapterInfo, tuning: &str) -> String {
    format!(
        "adapter={}; driver={} {}; backend={:?}; cpu={}; tuning={}; engine={}",
        info.name,
        info.driver,
        info.driver_info,
        info.backend,
        huprior3r_core::cpu::description(),
        tuning,
        env!("CARGO_PKG_VERSION")
    )
}

/// FNV-1a, for the cache file name (stable across builds, unlike `DefaultHasher`).
fn fnv64(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

impl Choices {
    /// No choices yet, for device `device`.
    pub fn new(device: &str) -> Choices {
        Choices {
            device: device.to_string(),
            map: BTreeMap::new(),
        }
    }

    /// The variant chosen for `key`, if any.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.map.get(key).map(|c| c.variant.as_str())
    }

    /// The cache file of device `device` in `dir`.
    pub fn path(dir: &Path, device: &str) -> PathBuf {
        dir.join(format!("tuning-{:016x}.txt", fnv64(device)))
    }

    /// The choices cached in `dir` for `device` (none when there is no file yet). A file that
    /// does not parse is an error naming it: it is never silently ignored or overwritten.
    pub fn load(dir: &Path, device: &str) -> Result<Choices> {
        let path = Choices::path(dir, device);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Choices::new(device)),
            Err(e) => {
                return Err(Error::input(
                    path.display().to_string(),
                    format!("tuning cache unreadable: {e}"),
                ))
            }
        };
        let bad = |line: usize, m: &str| {
            Error::input(
                path.display().to_string(),
                format!("tuning cache line {line}: {m} (delete the file to re-measure)"),
            )
        };
        let mut lines = text.lines();
        if lines.next() != Some(MAGIC) {
            return Err(bad(1, &format!("expected `{MAGIC}`")));
        }
        let stored = lines
            .next()
            .and_then(|l| l.strip_prefix("device\t"))
            .ok_or_else(|| bad(2, "expected `device<TAB>KEY`"))?;
        let mut c = Choices::new(device);
        if stored != device {
            // Same file name, another device (a 64-bit hash collision): start afresh; `save`
            // replaces the file.
            return Ok(c);
        }
        for (i, line) in lines.enumerate() {
            let f: Vec<&str> = line.split('\t').collect();
            let [kind, key, variant, times] = f[..] else {
                return Err(bad(i + 3, "expected `choice<TAB>KEY<TAB>VARIANT<TAB>NAME=MS,...`"));
            };
            if kind != "choice" {
                return Err(bad(i + 3, &format!("unknown record `{kind}`")));
            }
            let mut t = Vec::new();
            for item in times.split(',').filter(|s| !s.is_empty()) {
                let (n, ms) = item
                    .split_once('=')
                    .ok_or_else(|| bad(i + 3, "a time is not NAME=MS"))?;
                let ms: f64 = ms.parse().map_err(|_| bad(i + 3, &format!("`{ms}` is not a number")))?;
                t.push((n.to_string(), ms));
            }
            c.map.insert(
                key.to_string(),
                Choice {
                    variant: variant.to_string(),
                    times: t,
                },
            );
        }
        Ok(c)
    }

    /// Writes the choices to their cache file in `dir`: a temporary file renamed over the old one,
    /// so a reader never sees half a file.
    pub fn save(&self, dir: &Path) -> Result<()> {
        let path = Choices::path(dir, &self.device);
        let io = |e: std::io::Error| Error::input(path.display().to_string(), format!("writing the tuning cache: {e}"));
        std::fs::create_dir_all(dir).map_err(io)?;
        let mut s = format!("{MAGIC}\ndevice\t{}\n", self.device);
        for (k, c) in &self.map {
            let times: Vec<String> = c.times.iter().map(|(n, ms)| format!("{n}={ms:.3}")).collect();
            let _ = writeln!(s, "choice\t{k}\t{}\t{}", c.variant, times.join(","));
        }
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, s).map_err(io)?;
        std::fs::rename(&tmp, &path).map_err(io)
    }
}
