//! The reconstruction's pair cache, keyed by content: `OUT/cache/pair_IIIII_JJJJJ.safetensors`
//! holds one directed pair's prediction together with the digest of everything that made it
//! (the model's config and weights, the dtype, both frames' network inputs and priors, the
//! prediction-changing options) and a SHA-256 of its four tensors. A file whose key differs (other
//! inputs) or whose payload does not match its checksum (damage) is recomputed, never used.
//!
//! The batch size is not part of the key: batched and unbatched runs give the same bits
//! (docs/pipeline.md §1.4).

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::error::{Error, Result};
use crate::outputs::write_safetensors;
use huprior3r_core::HostTensor;
use huprior3r_model::weights::{SafetensorsFile, WeightSource};
use huprior3r_model::Network;

/// The safetensors metadata entry that holds the key and the payload checksum (one entry, so the
/// file's bytes do not depend on a hash map's order).
const META_KEY: &str = "huprior3r.pair_cache";
/// Bumped when what a key covers changes.
const KEY_VERSION: &str = "huprior3r pair cache v1";

/// Lower-case hex of a digest.
pub fn hex(d: &[u8]) -> String {
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// [`file_digest`], remembered per (path, size, modification time) for the process: `eval run`
/// reconstructs many sequences with one model, whose gigabytes are then hashed once.
fn file_digest_memo(path: &Path) -> Result<[u8; 32]> {
    use std::sync::{Mutex, OnceLock};
    type Memo = Mutex<HashMap<(std::path::PathBuf, u64, Option<std::time::SystemTime>), [u8; 32]>>;
    static MEMO: OnceLock<Memo> = OnceLock::new();
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    let key = (path.to_path_buf(), meta.len(), meta.modified().ok());
    let memo = MEMO.get_or_init(Default::default);
    if let Some(d) = memo.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
        return Ok(*d);
    }
    let d = file_digest(path)?;
    memo.lock().unwrap_or_else(|e| e.into_inner()).insert(key, d);
    Ok(d)
}

/// SHA-256 of a file, streamed (about 1.1 GB/s with SHA-NI on the 2-core AMD EPYC CI box).
pub fn file_digest(path: &Path) -> Result<[u8; 32]> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(|e| Error::io(path, e))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().into())
}

/// The model's identity: its config, device dtype and, when its path is known, the digest of its
/// weights file (a folder's `model.safetensors` and `config.json`, or the single file). Without a
/// path only the architecture is known, which a re-run with other weights of the same
/// architecture would not tell apart: callers that load from disk give the path.
pub fn model_identity(model: &Network, path: Option<&Path>) -> Result<String> {
    let mut h = Sha256::new();
    h.update(model.cfg.to_json().as_bytes());
    h.update(model.dtype().name().as_bytes());
    h.update(model.weight_bytes.to_le_bytes());
    match path {
        Some(p) if p.is_dir() => {
            h.update(file_digest_memo(&p.join("config.json"))?);
            h.update(file_digest_memo(&p.join("model.safetensors"))?);
        }
        Some(p) => h.update(file_digest_memo(p)?),
        None => h.update(b"no weights path"),
    }
    Ok(hex(&h.finalize()))
}

fn update_tensor(h: &mut Sha256, t: &HostTensor) {
    for d in &t.shape {
        h.update((*d as u64).to_le_bytes());
    }
    for x in &t.data {
        h.update(x.to_le_bytes());
    }
}

/// The digest of one frame's network input and priors (what the network sees of it).
pub fn frame_digest(tensor: &HostTensor, prior: Option<&(HostTensor, HostTensor)>) -> [u8; 32] {
    let mut h = Sha256::new();
    update_tensor(&mut h, tensor);
    match prior {
        Some((m, s)) => {
            h.update(b"prior");
            update_tensor(&mut h, m);
            update_tensor(&mut h, s);
        }
        None => h.update(b"no prior"),
    }
    h.finalize().into()
}

/// The key of the directed pair `(i, j)`: model, options and both frames' digests.
pub fn pair_key(model_id: &str, options: &str, fi: &[u8; 32], fj: &[u8; 32]) -> String {
    let mut h = Sha256::new();
    h.update(KEY_VERSION.as_bytes());
    h.update(model_id.as_bytes());
    h.update((options.len() as u64).to_le_bytes());
    h.update(options.as_bytes());
    h.update(fi);
    h.update(fj);
    hex(&h.finalize())
}

/// SHA-256 of tensors (shape and values), in order: a cache file's payload checksum.
pub(crate) fn payload_digest(t: &[&HostTensor]) -> String {
    let mut h = Sha256::new();
    for x in t {
        update_tensor(&mut h, x);
    }
    hex(&h.finalize())
}

/// What a cache lookup found (`T`: what a hit holds).
pub enum Lookup<T = [HostTensor; 4]> {
    /// The cached value, its key and checksum verified.
    Hit(T),
    /// No cache file.
    Missing,
    /// A cache file made from other inputs or options.
    Stale,
    /// A cache file that does not read back or whose payload fails its checksum (the reason).
    Damaged(String),
}

/// Looks up `path` for `key`; the tensors must be `[h, w, 3]` points and `[h, w]` confidences.
pub fn read(path: &Path, key: &str, (h, w): (usize, usize)) -> Lookup {
    if !path.exists() {
        return Lookup::Missing;
    }
    let f = match SafetensorsFile::open(path) {
        Ok(f) => f,
        Err(e) => return Lookup::Damaged(e.to_string()),
    };
    let meta: Option<serde_json::Value> = f.metadata().get(META_KEY).and_then(|m| serde_json::from_str(m).ok());
    let Some(meta) = meta else {
        // a file of an older version or another program: treated as made from other inputs
        return Lookup::Stale;
    };
    if meta.get("key").and_then(|k| k.as_str()) != Some(key) {
        return Lookup::Stale;
    }
    let get = |name: &str, shape: &[usize]| f.get(name, shape).map_err(|e| e.to_string());
    let tensors = (|| {
        Ok::<_, String>([
            get("view1.pts3d", &[h, w, 3])?,
            get("view1.conf", &[h, w])?,
            get("view2.pts3d_in_other_view", &[h, w, 3])?,
            get("view2.conf", &[h, w])?,
        ])
    })();
    let t = match tensors {
        Ok(t) => t,
        Err(e) => return Lookup::Damaged(e),
    };
    let want = meta.get("payload_sha256").and_then(|k| k.as_str()).unwrap_or("");
    if payload_digest(&[&t[0], &t[1], &t[2], &t[3]]) != want {
        return Lookup::Damaged("its tensors do not match their checksum".into());
    }
    Lookup::Hit(t)
}

/// Writes the prediction of a pair under `key` (atomically: a temp file renamed into place).
pub fn write(path: &Path, key: &str, pair: (usize, usize), t: [&HostTensor; 4]) -> Result<()> {
    let meta = serde_json::json!({
        "key": key,
        "pair": [pair.0, pair.1],
        "payload_sha256": payload_digest(&t),
    });
    write_safetensors(
        path,
        &[
            ("view1.pts3d", t[0]),
            ("view1.conf", t[1]),
            ("view2.pts3d_in_other_view", t[2]),
            ("view2.conf", t[3]),
        ],
        Some(HashMap::from([(META_KEY.to_string(), meta.to_string())])),
    )
}
