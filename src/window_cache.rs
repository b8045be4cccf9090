//! The windowed reconstruction's per-window results, keyed by content (docs/pipeline.md §10):
//! `OUT/cache/window_WWWWW.safetensors` holds one window's finished alignment — its depth and
//! confidence maps as tensors, its poses, focals, pair poses and losses as exact JSON numbers in the
//! metadata — with the digest of everything that made it (every pair key of the window and the
//! alignment options) and a SHA-256 of its tensors. A killed run resumes at the first window
//! without a valid file; a file whose key differs or whose tensors fail their checksum is
//! recomputed, never used.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::error::{Error, Result};
use crate::outputs::write_safetensors;
use crate::pair_cache::{hex, payload_digest};
use huprior3r_core::HostTensor;
use huprior3r_geometry::align::{AlignOptions, Alignment, Sim3};
use huprior3r_model::weights::{SafetensorsFile, WeightSource};

const META_KEY: &str = "huprior3r.window_cache";
/// Bumped when what a key covers changes.
const KEY_VERSION: &str = "huprior3r window cache v1";

/// `OUT/cache/window_WWWWW.safetensors`.
pub fn path(cache: &Path, w: usize) -> PathBuf {
    cache.join(format!("window_{w:05}.safetensors"))
}

/// The key of a window: its pairs' keys in order (each covers the model, the options and both
/// frames' inputs) and every alignment option but the thread count.
pub fn key(pair_keys: &[String], align: &AlignOptions, frames: std::ops::Range<usize>) -> String {
    let mut h = Sha256::new();
    h.update(KEY_VERSION.as_bytes());
    h.update((frames.start as u64).to_le_bytes());
    h.update((frames.end as u64).to_le_bytes());
    for k in pair_keys {
        h.update(k.as_bytes());
    }
    // Debug prints every field with f64's shortest exact form: a changed option changes the key.
    // The thread count changes no bit (docs/pipeline.md §2.7), so it is not part of it.
    let align = AlignOptions {
        threads: 0,
        ..align.clone()
    };
    h.update(format!("{align:?}").as_bytes());
    hex(&h.finalize())
}

/// What a lookup found: [`crate::pair_cache::Lookup`] holding a window's alignment.
pub type Lookup = crate::pair_cache::Lookup<Box<Alignment>>;

/// Looks up window `path` for `key`; its maps must be `n × h × w`.
pub fn read(path: &Path, key: &str, n: usize, (h, w): (usize, usize)) -> Lookup {
    if !path.exists() {
        return Lookup::Missing;
    }
    let f = match SafetensorsFile::open(path) {
        Ok(f) => f,
        Err(e) => return Lookup::Damaged(e.to_string()),
    };
    let Some(meta) = f
        .metadata()
        .get(META_KEY)
        .and_then(|m| serde_json::from_str::<serde_json::Value>(m).ok())
    else {
        return Lookup::Stale;
    };
    if meta.get("key").and_then(|k| k.as_str()) != Some(key) {
        return Lookup::Stale;
    }
    let tensors = (|| {
        Ok::<_, String>((
            f.get("depths", &[n, h, w]).map_err(|e| e.to_string())?,
            f.get("conf", &[n, h, w]).map_err(|e| e.to_string())?,
        ))
    })();
    let (depths, conf) = match tensors {
        Ok(t) => t,
        Err(e) => return Lookup::Damaged(e),
    };
    if meta.get("payload_sha256").and_then(|k| k.as_str()) != Some(&payload_digest(&[&depths, &conf])) {
        return Lookup::Damaged("its tensors do not match their checksum".into());
    }
    match serde_json::from_value::<Small>(meta["alignment"].clone()) {
        Ok(s) if s.poses_c2w.len() == n && s.focals.len() == n && s.edges.len() == s.pair_poses.len() => {
            let hw = h * w;
            let split = |t: HostTensor| -> Vec<Vec<f32>> { t.data.chunks(hw).map(|c| c.to_vec()).collect() };
            Lookup::Hit(Box::new(Alignment {
                h,
                w,
                poses_c2w: s.poses_c2w,
                focals: s.focals,
                principal_points: s.principal_points,
                depths: split(depths),
                conf: split(conf),
                edges: s.edges,
                pair_poses: s
                    .pair_poses
                    .iter()
                    .map(|p| Sim3 {
                        s: p[0],
                        r: [[p[1], p[2], p[3]], [p[4], p[5], p[6]], [p[7], p[8], p[9]]],
                        t: [p[10], p[11], p[12]],
                    })
                    .collect(),
                loss_history: s.loss_history,
                init_loss: s.init_loss,
                mst_edges: s.mst_edges,
                pnp_frames: s.pnp_frames,
                pnp_failed: s.pnp_failed,
                min_conf_thr: s.min_conf_thr,
                init_s: s.init_s,
                optimize_s: s.optimize_s,
            }))
        }
        Ok(_) => Lookup::Damaged("its alignment does not match the window's frames".into()),
        Err(e) => Lookup::Damaged(format!("its alignment record does not parse: {e}")),
    }
}

/// Everything of an [`Alignment`] but the maps, as exact JSON.
#[derive(serde::Serialize, serde::Deserialize)]
struct Small {
    poses_c2w: Vec<[[f64; 4]; 4]>,
    focals: Vec<f64>,
    principal_points: Vec<(f64, f64)>,
    edges: Vec<(usize, usize)>,
    /// s, R row-major, t.
    pair_poses: Vec<[f64; 13]>,
    loss_history: Vec<f64>,
    init_loss: f64,
    mst_edges: Vec<(usize, usize)>,
    pnp_frames: Vec<usize>,
    pnp_failed: Vec<usize>,
    min_conf_thr: f64,
    init_s: f64,
    optimize_s: f64,
}

/// Writes window `w`'s alignment under `key` (a temp file renamed into place).
pub fn write(path: &Path, key: &str, w: usize, al: &Alignment) -> Result<()> {
    let (n, hw) = (al.depths.len(), al.h * al.w);
    let stack = |maps: &[Vec<f32>]| -> Result<HostTensor> {
        let data: Vec<f32> = maps.iter().flatten().copied().collect();
        if data.len() != n * hw {
            return Err(Error::output(path, "a window's maps are not all h × w"));
        }
        Ok(HostTensor::new(&[n, al.h, al.w], data)?)
    };
    let (depths, conf) = (stack(&al.depths)?, stack(&al.conf)?);
    let small = Small {
        poses_c2w: al.poses_c2w.clone(),
        focals: al.focals.clone(),
        principal_points: al.principal_points.clone(),
        edges: al.edges.clone(),
        pair_poses: al
            .pair_poses
            .iter()
            .map(|p| {
                let r = p.r;
                [
                    p.s, r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2], p.t[0],
                    p.t[1], p.t[2],
                ]
            })
            .collect(),
        loss_history: al.loss_history.clone(),
        init_loss: al.init_loss,
        mst_edges: al.mst_edges.clone(),
        pnp_frames: al.pnp_frames.clone(),
        pnp_failed: al.pnp_failed.clone(),
        min_conf_thr: al.min_conf_thr,
        init_s: al.init_s,
        optimize_s: al.optimize_s,
    };
    let meta = serde_json::json!({
        "key": key,
        "window": w,
        "payload_sha256": payload_digest(&[&depths, &conf]),
        "alignment": small,
    });
    write_safetensors(
        path,
        &[("depths", &depths), ("conf", &conf)],
        Some(HashMap::from([(META_KEY.to_string(), meta.to_string())])),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_covers_the_options_that_change_bits_and_not_the_thread_count() {
        let pairs = vec!["a".to_string(), "b".to_string()];
        let base = AlignOptions::default();
        let k = key(&pairs, &base, 0..4);
        let threads = AlignOptions {
            threads: 1,
            ..base.clone()
        };
        assert_eq!(key(&pairs, &threads, 0..4), k);
        let iters = AlignOptions {
            iters: base.iters + 1,
            ..base.clone()
        };
        assert_ne!(key(&pairs, &iters, 0..4), k);
        assert_ne!(key(&pairs, &base, 1..5), k);
        assert_ne!(key(&pairs[..1], &base, 0..4), k);
    }
}
