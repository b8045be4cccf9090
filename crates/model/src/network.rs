//! The DUSt3R-family network (`AsymmetricCroCo3DStereo`, docs/model.md §3–§9, with the prior branch
//! and the refinement network of docs/model.md §12–§14): loading, and the builders of its graphs.
//!
//! The module tree mirrors the checkpoint key tree: the encoder (`patch_embed`, `enc_blocks.E`,
//! `enc_norm`), the decoder (`decoder_embed`, `dec_blocks.L` / `dec_blocks2.L`, `dec_norm`,
//! `downstream_head{1,2}`), the prior branch (`pm_mono`, `pm_smpl`, `ffm{1,2}`, `dec_blocks_pc`,
//! `zero_convs`, …) and the refinement network (`ref.*`). Loading converts every tensor to the engine
//! layout, uploads it once and (unless asked to keep it) drops the host copy. The builders emit
//! static graphs; `session.rs` compiles them once per shape and runs them.

use std::path::Path;
use std::sync::Arc;

use huprior3r_core::DType;
use huprior3r_engine::device::Device;
use huprior3r_engine::graph::{Graph, TensorId};

use crate::block::View;
use crate::cache::Cache;
use crate::config::{Config, PriorConfig};
use crate::decoder::Decoder;
use crate::encoder::Encoder;
use crate::error::{Error, Result};
use crate::layers::Loader;
use crate::ports::{Dump, Port, Scope};
use crate::prior_branch::{detect_prior_branch, PointTokens, PriorBranch};
use crate::refine_branch::RefineBranch;
use crate::stage::Stage;
pub use crate::weights::LoadOptions;
use crate::weights::{RandomWeights, SafetensorsFile, Vb, WeightSource};

/// A loaded DUSt3R-family model: DUSt3R and MonST3R, and with a prior branch Align3R and
/// HuPrior3R (with or without the refinement network).
pub struct Network {
    /// The architecture (with the prior branch and refinement network the checkpoint holds).
    pub cfg: Config,
    pub(crate) device: Device,
    encoder: Encoder,
    decoder: Decoder,
    pub(crate) prior_branch: Option<PriorBranch>,
    refine: Option<RefineBranch>,
    /// Bytes of all weights as stored on the device.
    pub weight_bytes: u64,
    /// How the weights were loaded.
    pub opts: LoadOptions,
    pub(crate) cache: Cache,
}

/// Keys a checkpoint may hold that the inference forward never reads (docs/model.md §14.4).
fn expected_unused(key: &str) -> bool {
    key == "mask_token"
        || key.contains(".dpt.scratch.refinenet4.resConfUnit1.")
        || key.contains(".dpt.scratch.layer_rn.")
}

/// Resolves a model path to its config and weights file: a folder with `config.json` and
/// `model.safetensors`, or a single `.safetensors` with the config JSON in its metadata.
pub fn open_model(path: &Path) -> Result<(Config, SafetensorsFile)> {
    let io = |p: &Path, e| Error::Io {
        path: p.display().to_string(),
        source: e,
    };
    if path.is_dir() {
        let cfg_path = path.join("config.json");
        let text = std::fs::read_to_string(&cfg_path).map_err(|e| io(&cfg_path, e))?;
        let cfg = Config::from_json(&text, &cfg_path.display().to_string())?;
        let st = path.join("model.safetensors");
        if !st.exists() {
            return Err(Error::input(
                path.display().to_string(),
                "model folder has no model.safetensors",
            ));
        }
        Ok((cfg, SafetensorsFile::open(&st)?))
    } else {
        let file = SafetensorsFile::open(path)?;
        let text = file.metadata().get("config").ok_or_else(|| Error::config(
            path.display().to_string(),
            "a single-file model needs its config JSON under the safetensors metadata key `config` (or pass a folder with config.json)",
        ))?;
        let cfg = Config::from_json(text, &format!("{} (metadata `config`)", path.display()))?;
        Ok((cfg, file))
    }
}

impl Network {
    /// Loads a model: a folder with `config.json` and `model.safetensors` (the Hugging Face
    /// layout), or a single `.safetensors` whose metadata holds the config JSON under `config`.
    /// The prior branch and the refinement network are detected from the tensor names.
    pub fn load(device: &Device, path: &Path, opts: LoadOptions) -> Result<Network> {
        let (mut cfg, file) = open_model(path)?;
        let detected = detect_prior_branch(&file.names());
        match (cfg.prior, detected) {
            (Some(stated), Some(found)) if stated != found => {
                return Err(Error::config(
                    path.display().to_string(),
                    format!(
                        "config states fusion `{}` with pm_depth {}, but the tensors are those of fusion `{}` with pm_depth {}",
                        stated.fusion.name(),
                        stated.pm_depth,
                        found.fusion.name(),
                        found.pm_depth
                    ),
                ))
            }
            (Some(_), None) => {
                return Err(Error::config(
                    path.display().to_string(),
                    "config states a prior branch (fusion / pm_depth) but the checkpoint has no pm_mono / patch_embed_point_cloud tensors",
                ))
            }
            _ => cfg.prior = detected,
        }
        cfg.refine = file.names().iter().any(|n| n.starts_with("ref."));
        let file = Arc::new(file);
        let model = Network::from_source(device, cfg, file.clone(), opts)?;
        let unexpected: Vec<String> = file.unused().into_iter().filter(|k| !expected_unused(k)).collect();
        if !unexpected.is_empty() {
            return Err(Error::input(
                path.display().to_string(),
                format!(
                    "holds {} tensors this {} architecture does not use (a checkpoint of another architecture?): {}{}",
                    unexpected.len(),
                    model.cfg.head_type.name(),
                    unexpected.iter().take(5).cloned().collect::<Vec<_>>().join(", "),
                    if unexpected.len() > 5 { ", …" } else { "" }
                ),
            ));
        }
        Ok(model)
    }

    /// A model of `cfg` with seeded random weights (benchmarks, tests).
    pub fn random(device: &Device, cfg: Config, seed: u64, opts: LoadOptions) -> Result<Network> {
        Network::from_source(device, cfg, Arc::new(RandomWeights { seed }), opts)
    }

    /// Builds the module tree from any weight source.
    pub fn from_source(device: &Device, cfg: Config, src: Arc<dyn WeightSource>, opts: LoadOptions) -> Result<Network> {
        cfg.validate("model config")?;
        let vb = Vb::new(src);
        let mut l = Loader::new(device, opts);
        let encoder = Encoder::load(&mut l, &vb, &cfg)?;
        let decoder = Decoder::load(&mut l, &vb, &cfg)?;
        let prior_branch = match cfg.prior {
            Some(pc) => Some(PriorBranch::load(&mut l, &vb, &cfg, pc)?),
            None => None,
        };
        let refine = if cfg.refine {
            Some(RefineBranch::load(&mut l, &vb, &cfg)?)
        } else {
            None
        };
        // Weight uploads were queued; finish them so upload errors surface at load.
        device.wait()?;
        Ok(Network {
            weight_bytes: l.weight_bytes,
            opts,
            cfg,
            device: device.clone(),
            encoder,
            decoder,
            prior_branch,
            refine,
            cache: Cache::default(),
        })
    }

    /// The static graph of one pair: inputs `view1.img [H1, W1, 3]` and `view2.img [H2, W2, 3]`
    /// (normalised RGB, channels-last) and, with a prior branch, the network priors
    /// `view{1,2}.pts_mono` / `view{1,2}.pts_smpl [H, W, 3]`; outputs `view1.out` / `view2.out`
    /// `[H, W, 4]` = (x, y, z, conf) after post-processing, and with `dump` the intermediates of
    /// [`PairOutput`](crate::PairOutput). Names: [`crate::ports`].
    pub fn build_pair(&self, s1: (usize, usize), s2: (usize, usize), dump: bool) -> Result<Graph> {
        self.build_global(s1, s2, dump, false)
    }

    /// [`Network::build_pair`], with `scene` also outputting the scene tokens the refinement
    /// pass reads (`view{V}.scene.{i}`, i = 0..=n_pc).
    pub(crate) fn build_global(
        &self,
        s1: (usize, usize),
        s2: (usize, usize),
        dump: bool,
        scene: bool,
    ) -> Result<Graph> {
        let mut graph = Graph::new();
        self.build_pair_into(&mut graph, Scope::Pair, [s1, s2], dump, scene)?;
        Ok(graph)
    }

    /// The global graph of `batch` independent pairs of the shapes `s1` / `s2` (no dumps): slot k
    /// is the pair network with every name prefixed by [`batch_prefix`](crate::batch_prefix)
    /// (`b{k}.view1.img`, …, `b{k}.view2.out`), all slots reading the same weight constants. One
    /// slot is exactly the graph of [`Network::build_pair`], names unprefixed.
    pub fn build_batched(&self, s1: (usize, usize), s2: (usize, usize), batch: usize) -> Result<Graph> {
        check_batch(batch)?;
        let mut graph = Graph::new();
        for k in 0..batch {
            self.build_pair_into(&mut graph, Scope::slot(batch, k), [s1, s2], false, false)?;
        }
        Ok(graph)
    }

    /// Adds one pair network to `graph`, every input, node and output in `scope`.
    fn build_pair_into(
        &self,
        graph: &mut Graph,
        scope: Scope,
        shapes: [(usize, usize); 2],
        dump: bool,
        scene: bool,
    ) -> Result<()> {
        let mut st = Stage {
            g: graph,
            dump,
            inputs: scope,
            nodes: scope,
        };
        let (views, enc) = self.encode(&mut st, shapes)?;
        let pts = self.point_tokens(&mut st, shapes, views, enc)?;
        let mut f = enc;
        for v in 0..2 {
            f[v] = self.decoder.embed(&mut st, v, enc[v])?;
            st.dump(v, Dump::DecEmbed, f[v])?;
        }
        // The point-token streams of each view, advanced by the decoder layers.
        let mut streams = pts;
        if let (Some(pb), Some(s)) = (&self.prior_branch, &streams) {
            for v in 0..2 {
                let at = st.at(v);
                f[v] = pb.inject(st.g, &at, 0, f[v], s[v])?;
                st.dump(v, Dump::DecInject0, f[v])?;
                if scene {
                    st.output(v, Port::Scene(0), f[v])?;
                }
            }
        }
        let n_pc = self.cfg.n_pc();
        let dec = self.decoder.lockstep(&mut st, f, enc, views, |st, v, l, x| {
            let (Some(pb), Some(s)) = (self.prior_branch.as_ref(), streams.as_mut()) else {
                return Ok(x);
            };
            if l >= n_pc {
                return Ok(x);
            }
            s[v] = pb.step(st, v, l, s[v], views[v])?;
            let at = st.at(v);
            let x = pb.inject(st.g, &at, l + 1, x, s[v])?;
            if scene {
                st.output(v, Port::Scene(l + 1), x)?;
            }
            Ok(x)
        })?;
        self.decoder.heads_out(&mut st, dec, views)
    }

    /// The encoder on both views (inputs [`Port::Image`]).
    fn encode(&self, st: &mut Stage, shapes: [(usize, usize); 2]) -> Result<([View; 2], [TensorId; 2])> {
        let (v1, e1) = self.encoder.forward(st, 0, shapes[0])?;
        let (v2, e2) = self.encoder.forward(st, 1, shapes[1])?;
        Ok(([v1, v2], [e1, e2]))
    }

    /// The prior branch's point tokens of both views (inputs [`Port::PtsMono`] /
    /// [`Port::PtsSmpl`]); `None` without a prior branch.
    fn point_tokens(
        &self,
        st: &mut Stage,
        shapes: [(usize, usize); 2],
        views: [View; 2],
        enc: [TensorId; 2],
    ) -> Result<Option<[PointTokens; 2]>> {
        let Some(pb) = &self.prior_branch else { return Ok(None) };
        Ok(Some([
            pb.tokens(st, 0, shapes[0], views[0], enc[0])?,
            pb.tokens(st, 1, shapes[1], views[1], enc[1])?,
        ]))
    }

    /// The refinement graph (docs/model.md §13): the global encoder and prior branch on the crop
    /// inputs `crop.view{V}.*`, the point guides `crop.view{V}.pts_point`, the `ref.*` decoders
    /// with `ref.cross` attention to the scene tokens `view{V}.scene.{i}`, the `ref.` heads;
    /// outputs `refine.view{V}.out` (and with `dump` the `refine.`-scoped intermediates).
    pub fn build_refine(&self, s1: (usize, usize), s2: (usize, usize), dump: bool) -> Result<Graph> {
        let rb = self.refine_branch()?;
        let pb = self
            .prior_branch
            .as_ref()
            .ok_or_else(|| Error::Graph("refinement needs the prior branch".into()))?;
        let shapes = [s1, s2];
        let mut graph = Graph::new();
        let mut st = Stage {
            g: &mut graph,
            dump,
            inputs: Scope::Crop,
            nodes: Scope::Refine,
        };
        let (views, enc) = self.encode(&mut st, shapes)?;
        let pts = [
            pb.tokens(&mut st, 0, shapes[0], views[0], enc[0])?,
            pb.tokens(&mut st, 1, shapes[1], views[1], enc[1])?,
        ];
        rb.forward(&mut st, pb, shapes, views, enc, pts)?;
        Ok(graph)
    }

    /// Whether the model has the refinement network (`ref.*`).
    pub fn has_refine(&self) -> bool {
        self.refine.is_some()
    }

    /// The refinement network, or the error that the checkpoint has none.
    pub(crate) fn refine_branch(&self) -> Result<&RefineBranch> {
        self.refine.as_ref().ok_or_else(|| {
            Error::config(
                "refinement",
                "this checkpoint has no refinement network (no ref.* tensors); run without refinement",
            )
        })
    }

    /// The prior branch's configuration, if the model has one (Align3R / HuPrior3R).
    pub fn prior_config(&self) -> Option<PriorConfig> {
        self.prior_branch.as_ref().map(|p| p.cfg)
    }

    /// The device the weights live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Storage type of the matrix weights.
    pub fn dtype(&self) -> DType {
        self.opts.dtype
    }
}

/// A batch needs at least one pair.
pub(crate) fn check_batch(batch: usize) -> Result<()> {
    if batch == 0 {
        return Err(Error::input("batch", "a batch needs at least one pair"));
    }
    Ok(())
}
