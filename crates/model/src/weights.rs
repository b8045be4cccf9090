//! Weight sources for model constructors: a memory-mapped safetensors checkpoint with the
//! official key names, or seeded random weights of the same shapes (benchmarks and tests).
//!
//! Constructors walk the module tree with a [`Vb`] (a prefix over a source, like candle's
//! `VarBuilder`): `vb.pp("enc_blocks").pp(3).get("attn.qkv.weight", &[3 * c, c])` fetches
//! `enc_blocks.3.attn.qkv.weight` and fails with that full dotted name and both shapes when the
//! tensor is missing or mis-shaped.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use memmap2::Mmap;
use safetensors::{Dtype, SafeTensors};

use crate::error::{Error, Result};
use huprior3r_core::{DType, HostTensor, Rng};

/// Where a model's tensors come from. Shapes are in the checkpoint's (PyTorch) layout.
pub trait WeightSource: Send + Sync {
    /// The tensor `name`, as f32, checked against `shape`.
    fn get(&self, name: &str, shape: &[usize]) -> Result<HostTensor>;
    /// Whether the source holds `name` (for aliased keys).
    fn contains(&self, name: &str) -> bool;
    /// What the source is, for error messages.
    fn describe(&self) -> String;
}

/// Where one tensor sits in a safetensors file.
struct StoredTensor {
    dtype: Dtype,
    shape: Vec<usize>,
    /// Byte range in the data section.
    offsets: (usize, usize),
}

/// A safetensors file, memory-mapped; tensors are read (and converted from f16/bf16) on request.
pub struct SafetensorsFile {
    path: PathBuf,
    mmap: Mmap,
    data_start: usize,
    infos: HashMap<String, StoredTensor>,
    metadata: HashMap<String, String>,
    used: Mutex<BTreeSet<String>>,
}

impl SafetensorsFile {
    /// Maps and validates the file (header and data offsets); tensors are read on request.
    pub fn open(path: &Path) -> Result<SafetensorsFile> {
        let io = |e| Error::Io {
            path: path.display().to_string(),
            source: e,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        // SAFETY: the map is read-only; a checkpoint modified while mapped is outside our contract.
        let mmap = unsafe { Mmap::map(&file) }.map_err(io)?;
        let corrupt = |msg: String| {
            Error::input(
                path.display().to_string(),
                format!("not a valid safetensors file ({msg})"),
            )
        };
        // Full validation (header, offsets covering the data exactly: catches truncation).
        SafeTensors::deserialize(&mmap).map_err(|e| corrupt(e.to_string()))?;
        let (n, meta) = SafeTensors::read_metadata(&mmap).map_err(|e| corrupt(e.to_string()))?;
        let infos = meta
            .tensors()
            .into_iter()
            .map(|(k, i)| {
                let t = StoredTensor {
                    dtype: i.dtype,
                    shape: i.shape.clone(),
                    offsets: i.data_offsets,
                };
                (k, t)
            })
            .collect();
        Ok(SafetensorsFile {
            path: path.to_path_buf(),
            data_start: 8 + n,
            infos,
            metadata: meta.metadata().clone().unwrap_or_default(),
            mmap,
            used: Mutex::new(BTreeSet::new()),
        })
    }

    /// The header's `__metadata__` (a single-file model keeps its config JSON under `config`).
    pub fn metadata(&self) -> &HashMap<String, String> {
        &self.metadata
    }

    /// Every tensor name in the file.
    pub fn names(&self) -> BTreeSet<String> {
        self.infos.keys().cloned().collect()
    }

    /// Keys the file holds that no constructor asked for.
    pub fn unused(&self) -> Vec<String> {
        let used = self.used.lock().unwrap_or_else(|e| e.into_inner());
        self.infos
            .keys()
            .filter(|k| !used.contains(*k))
            .cloned()
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect()
    }

    /// Drops the mapped pages of a tensor already copied out. Without this the checkpoint's pages
    /// stay resident beside the uploaded weights until the file is closed: a ViT-L checkpoint
    /// added its whole size to the peak RSS of `pair`. The advice can only fail on a range
    /// outside the map (it is inside) and merely leaves the pages cached if it does.
    fn release_pages(&self, offset: usize, len: usize) {
        #[cfg(unix)]
        // SAFETY: the map is a read-only shared map of a file, so dropped pages fault back in
        // with the same bytes if anything reads them again (a rounded-down page start may cover
        // the end of a neighbouring tensor); nothing is written and no byte changes.
        unsafe {
            let _ = self
                .mmap
                .unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, offset, len);
        }
        #[cfg(not(unix))]
        let _ = (offset, len);
    }

    /// Total bytes of tensor data in the file.
    pub fn data_bytes(&self) -> usize {
        self.mmap.len() - self.data_start
    }
}

impl WeightSource for SafetensorsFile {
    fn get(&self, name: &str, shape: &[usize]) -> Result<HostTensor> {
        let StoredTensor {
            dtype,
            shape: file_shape,
            offsets: (a, b),
        } = self.infos.get(name).ok_or_else(|| {
            Error::input(
                name,
                format!("missing from {} (expected shape {shape:?})", self.path.display()),
            )
        })?;
        if file_shape != shape {
            return Err(Error::input(
                name,
                format!(
                    "has shape {file_shape:?} in {}, the model config expects {shape:?}",
                    self.path.display()
                ),
            ));
        }
        let bytes = &self.mmap[self.data_start + a..self.data_start + b];
        let data: Vec<f32> = match dtype {
            Dtype::F32 => bytemuck::pod_collect_to_vec(bytes),
            Dtype::F16 => bytemuck::pod_collect_to_vec::<u8, u16>(bytes)
                .into_iter()
                .map(|h| half::f16::from_bits(h).to_f32())
                .collect(),
            Dtype::BF16 => bytemuck::pod_collect_to_vec::<u8, u16>(bytes)
                .into_iter()
                .map(|h| half::bf16::from_bits(h).to_f32())
                .collect(),
            other => {
                return Err(Error::input(
                    name,
                    format!("has dtype {other:?}; weights must be F32, F16 or BF16"),
                ))
            }
        };
        self.release_pages(self.data_start + a, b - a);
        if let Some(i) = data.iter().position(|x| !x.is_finite()) {
            return Err(Error::input(
                name,
                format!("holds a non-finite value ({}) at flat index {i}", data[i]),
            ));
        }
        self.used
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(name.to_string());
        Ok(HostTensor::new(shape, data)?)
    }

    fn contains(&self, name: &str) -> bool {
        self.infos.contains_key(name)
    }

    fn describe(&self) -> String {
        self.path.display().to_string()
    }
}

/// Seeded random weights of any requested shape: each tensor's values depend only on the seed and
/// the tensor's name. Norm weights (`*norm*.weight`) are near 1; other tensors are uniform in
/// ±1/√fan_in (fan_in = product of all dims but the first), so activations stay O(1) through
/// deep stacks.
pub struct RandomWeights {
    /// The seed every tensor's values derive from (with the tensor's name).
    pub seed: u64,
}

impl WeightSource for RandomWeights {
    fn get(&self, name: &str, shape: &[usize]) -> Result<HostTensor> {
        let h = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        });
        let mut rng = Rng::new(self.seed ^ h);
        let is_norm = name
            .rsplit('.')
            .nth(1)
            .is_some_and(|m| m.starts_with("norm") || m.ends_with("_norm"));
        if is_norm && name.ends_with(".weight") {
            return Ok(rng.tensor(shape, 0.8, 1.2));
        }
        let fan_in: usize = if shape.len() > 1 {
            shape[1..].iter().product()
        } else {
            shape[0]
        };
        let s = if name.ends_with(".bias") {
            0.1
        } else {
            1.0 / (fan_in as f32).sqrt()
        };
        Ok(rng.tensor(shape, -s, s))
    }

    /// Every tensor under its canonical name; the aliases a checkpoint may use instead
    /// (`patch_embed_point_cloud.*`, `scratch.layer_rn.*`) are absent.
    fn contains(&self, name: &str) -> bool {
        !name.starts_with("patch_embed_point_cloud.") && !name.contains(".scratch.layer_rn.")
    }

    fn describe(&self) -> String {
        format!("random weights (seed {})", self.seed)
    }
}

/// A dotted prefix over a weight source, and the module's path in graph node names.
///
/// Both usually grow together ([`Vb::pp`]); a checkpoint level that the module tree does not
/// name in the graph (the `ref.` root of the refinement branch, the `.proj` of a patch
/// embedding, the `.0` of a one-layer `Sequential`) grows only the key ([`Vb::key_pp`]), and a
/// module stored under an alias keeps its own path ([`Vb::or_alias`]).
#[derive(Clone)]
pub struct Vb {
    src: Arc<dyn WeightSource>,
    prefix: String,
    path: String,
}

/// `a.b`, or `b` under an empty `a`.
fn join(a: &str, b: &str) -> String {
    if a.is_empty() {
        b.to_string()
    } else {
        format!("{a}.{b}")
    }
}

impl Vb {
    /// The root of `src`.
    pub fn new(src: Arc<dyn WeightSource>) -> Vb {
        Vb {
            src,
            prefix: String::new(),
            path: String::new(),
        }
    }

    /// The sub-module `part`: key `prefix.part`, path `path.part`.
    pub fn pp(&self, part: impl std::fmt::Display) -> Vb {
        let part = part.to_string();
        Vb {
            src: self.src.clone(),
            prefix: join(&self.prefix, &part),
            path: join(&self.path, &part),
        }
    }

    /// A checkpoint level the graph does not name: key `prefix.part`, the path unchanged.
    pub fn key_pp(&self, part: impl std::fmt::Display) -> Vb {
        Vb {
            src: self.src.clone(),
            prefix: join(&self.prefix, &part.to_string()),
            path: self.path.clone(),
        }
    }

    /// This module read from `alias`'s keys when the source lacks this module's `key` but holds
    /// the alias's (a checkpoint may store one tensor under either name); the path stays this
    /// module's.
    pub fn or_alias(&self, alias: &Vb, key: &str) -> Vb {
        if !self.contains(key) && alias.contains(key) {
            Vb {
                src: self.src.clone(),
                prefix: alias.prefix.clone(),
                path: self.path.clone(),
            }
        } else {
            self.clone()
        }
    }

    /// The full dotted checkpoint name of `key` under this prefix.
    pub fn name(&self, key: &str) -> String {
        join(&self.prefix, key)
    }

    /// The module's path below its branch root, as graph node names spell it (the per-view
    /// scope, e.g. `view1.`, goes in front).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The tensor `key` under this prefix, checked against `shape`.
    pub fn get(&self, key: &str, shape: &[usize]) -> Result<HostTensor> {
        self.src.get(&self.name(key), shape)
    }

    /// Whether the source holds `key` under this prefix.
    pub fn contains(&self, key: &str) -> bool {
        self.src.contains(&self.name(key))
    }
}

/// How weights are stored on the device, and whether the host copy is kept.
#[derive(Clone, Copy, Debug)]
pub struct LoadOptions {
    /// Storage type of the matrix and conv weights (biases and norms stay f32).
    pub dtype: DType,
    /// Keep each weight's host bytes after upload (needed for CPU reference forwards; doubles
    /// host memory for real models).
    pub keep_host: bool,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            dtype: DType::F32,
            keep_host: false,
        }
    }
}
