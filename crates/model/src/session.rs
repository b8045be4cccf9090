//! Running the network: each graph is compiled on first use and cached (per pair of shapes,
//! dump flag, pass and batch size; the point guide per crop), then replayed. [`Network::pair`]
//! runs one pair, [`Network::pairs_batched`] several pairs of one shape as one graph of
//! independent copies, [`Network::global_pass`] + [`Network::refine_pair`] a refined pair.

use std::sync::Arc;

use huprior3r_core::HostTensor;
use huprior3r_engine::graph::{ExecOptions, Executable, Graph};

use crate::cache::{lock, Cache, GraphKey, GuideKey, Pass, GUIDE_CACHE};
use crate::error::{Error, Result};
use crate::feed::{
    named, parse_outputs, refs, split_outputs, Checked, GlobalPass, PairOutput, PairPriors, RefineInputs,
};
use crate::network::{check_batch, Network};
use crate::ports::{Port, PortName, Scope};

impl Network {
    /// Compiles this model's graphs with `exec` from now on (e.g. `reuse: false`, every node in its
    /// own buffer, to bisect an aliasing bug); drops the graphs compiled so far.
    pub fn set_exec_options(&mut self, exec: ExecOptions) {
        self.cache = Cache {
            exec,
            ..Cache::default()
        };
    }

    /// The options this model's graphs are compiled with.
    pub fn exec_options(&self) -> &ExecOptions {
        &self.cache.exec
    }

    /// The compiled graph for a pair of shapes, compiled on first use and cached.
    pub fn executable(&self, s1: (usize, usize), s2: (usize, usize), dump: bool) -> Result<Arc<Executable>> {
        self.executable_for(s1, s2, dump, Pass::Global)
    }

    /// The compiled graph of [`Network::build_batched`], compiled once per (shapes, batch) and
    /// cached; batch 1 is the same executable as [`Network::executable`] without dumps.
    pub fn batched_executable(&self, s1: (usize, usize), s2: (usize, usize), batch: usize) -> Result<Arc<Executable>> {
        check_batch(batch)?;
        self.compiled(GraphKey {
            shape1: s1,
            shape2: s2,
            dump: false,
            pass: Pass::Global,
            batch,
        })
    }

    /// The compiled refinement graph for a pair of crop shapes (the network shapes of the views).
    pub fn refine_executable(&self, s1: (usize, usize), s2: (usize, usize)) -> Result<Arc<Executable>> {
        self.executable_for(s1, s2, false, Pass::Refine)
    }

    /// The compiled global graph that keeps the scene tokens.
    pub fn global_scene_executable(&self, s1: (usize, usize), s2: (usize, usize)) -> Result<Arc<Executable>> {
        self.executable_for(s1, s2, false, Pass::GlobalScene)
    }

    fn executable_for(
        &self,
        s1: (usize, usize),
        s2: (usize, usize),
        dump: bool,
        pass: Pass,
    ) -> Result<Arc<Executable>> {
        self.compiled(GraphKey {
            shape1: s1,
            shape2: s2,
            dump,
            pass,
            batch: 1,
        })
    }

    fn compiled(&self, key: GraphKey) -> Result<Arc<Executable>> {
        if let Some(e) = lock(&self.cache.graphs).get(&key) {
            return Ok(e.clone());
        }
        let (s1, s2, dump) = (key.shape1, key.shape2, key.dump);
        let g = match (key.pass, key.batch) {
            (Pass::Global, 1) => self.build_global(s1, s2, dump, false)?,
            (Pass::Global, b) => self.build_batched(s1, s2, b)?,
            (Pass::GlobalScene, _) => self.build_global(s1, s2, dump, true)?,
            (Pass::Refine, _) => self.build_refine(s1, s2, dump)?,
        };
        let exe = Arc::new(Executable::compile(&self.device, &g, &self.cache.exec)?);
        lock(&self.cache.graphs).insert(key, exe.clone());
        Ok(exe)
    }

    /// Runs one pair of normalised images `[H, W, 3]` (see `preprocess`) through a model
    /// without a prior branch (DUSt3R / MonST3R).
    pub fn pair(&self, img1: &HostTensor, img2: &HostTensor, dump: bool) -> Result<PairOutput> {
        self.pair_with_priors(img1, img2, None, dump)
    }

    /// Runs one pair; the network priors `priors` are required exactly when the model has a
    /// prior branch (Align3R / HuPrior3R).
    pub fn pair_with_priors(
        &self,
        img1: &HostTensor,
        img2: &HostTensor,
        priors: Option<&PairPriors>,
        dump: bool,
    ) -> Result<PairOutput> {
        let Checked { s1, s2, feed } = self.pair_feed(img1, img2, priors)?;
        let exe = self.executable(s1, s2, dump)?;
        let outs = exe.run(&refs(&named(&feed)))?;
        Ok(split_outputs(parse_outputs(outs.0)?)?.out)
    }

    /// The same pair through the ops' CPU references (needs `keep_host`): the oracle of the
    /// network tests where no golden data exists.
    pub fn pair_reference(
        &self,
        img1: &HostTensor,
        img2: &HostTensor,
        priors: Option<&PairPriors>,
        dump: bool,
    ) -> Result<PairOutput> {
        let Checked { s1, s2, feed } = self.pair_feed(img1, img2, priors)?;
        let g = self.build_pair(s1, s2, dump)?;
        Ok(split_outputs(parse_outputs(g.run_reference(&refs(&named(&feed)))?)?)?.out)
    }

    /// Runs several independent pairs of one pair of shapes as one graph (the global pass, no
    /// dumps); network priors as in [`Network::pair_with_priors`]. The outputs are in the pairs'
    /// order and equal, bit for bit, what each pair gives alone.
    pub fn pairs_batched(&self, pairs: &[(&HostTensor, &HostTensor, Option<&PairPriors>)]) -> Result<Vec<PairOutput>> {
        let Checked { s1, s2, feed } = self.batched_feed(pairs)?;
        let b = pairs.len();
        let exe = self.batched_executable(s1, s2, b)?;
        let mut per: Vec<Vec<_>> = (0..b).map(|_| Vec::new()).collect();
        for (port, name, t) in parse_outputs(exe.run(&refs(&named(&feed)))?.0)? {
            let k = (0..b)
                .find(|&k| Scope::slot(b, k) == port.scope)
                .ok_or_else(|| Error::Graph(format!("batched graph output `{name}` names no slot")))?;
            per[k].push((port, name, t));
        }
        per.into_iter().map(|outs| Ok(split_outputs(outs)?.out)).collect()
    }

    /// The global pass of a pair that keeps the scene tokens refinement attends to (read back,
    /// not recomputed).
    pub fn global_pass(
        &self,
        img1: &HostTensor,
        img2: &HostTensor,
        priors: Option<&PairPriors>,
        dump: bool,
    ) -> Result<GlobalPass> {
        self.refine_branch()?;
        let Checked { s1, s2, feed } = self.pair_feed(img1, img2, priors)?;
        let exe = self.executable_for(s1, s2, dump, Pass::GlobalScene)?;
        let mut split = split_outputs(parse_outputs(exe.run(&refs(&named(&feed)))?.0)?)?;
        let mut scene: [Vec<HostTensor>; 2] = [Vec::new(), Vec::new()];
        for (v, sv) in scene.iter_mut().enumerate() {
            for i in 0..=self.cfg.n_pc() {
                let t = split.scene[v].remove(&i).ok_or_else(|| {
                    let name = PortName::new(Scope::Pair, v, Port::Scene(i)).name();
                    Error::Graph(format!("global pass lacks `{name}`"))
                })?;
                sv.push(t);
            }
        }
        Ok(GlobalPass { out: split.out, scene })
    }

    /// The refinement pass of a pair (docs/model.md §13): `refine.view1.out` etc. as a
    /// [`PairOutput`] over the crops (in view 1's crop camera frame, like the global outputs).
    pub fn refine_pair(&self, global: &GlobalPass, inputs: &RefineInputs, dump: bool) -> Result<PairOutput> {
        let Checked { s1, s2, feed } = self.refine_feed(global, inputs)?;
        let exe = self.executable_for(s1, s2, dump, Pass::Refine)?;
        Ok(split_outputs(parse_outputs(exe.run(&refs(&named(&feed)))?.0)?)?.out)
    }

    /// `X_point = bicubic(X[y0:y1, x0:x1], size = (H, W))` (PyTorch bicubic, a = −0.75,
    /// align_corners = false, taps clamped at the box border) on the engine: the global points of
    /// a view resampled to its crop. `box_net = [x0, y0, x1, y1]`, end-exclusive. The graph is
    /// compiled once per (map shape, box, size) and the last few are kept.
    pub fn point_guide(&self, pts: &HostTensor, box_net: [usize; 4], (h, w): (usize, usize)) -> Result<HostTensor> {
        let [x0, y0, x1, y1] = box_net;
        let (ph, pw) = match pts.shape.as_slice() {
            &[a, b, 3] => (a, b),
            s => return Err(Error::input("global points", format!("expected [H, W, 3], got {s:?}"))),
        };
        if x0 >= x1 || y0 >= y1 || x1 > pw || y1 > ph {
            return Err(Error::input(
                "box_net",
                format!("box {box_net:?} is empty or outside the {pw}×{ph} map"),
            ));
        }
        let key = GuideKey {
            pts: (ph, pw),
            box_net,
            size: (h, w),
        };
        let exe = self.guide_executable(key)?;
        let out = exe.run(&[(GUIDE_IN, pts)])?;
        Ok(out.get(GUIDE_OUT)?.clone())
    }

    fn guide_executable(&self, key: GuideKey) -> Result<Arc<Executable>> {
        {
            let mut guides = lock(&self.cache.guides);
            if let Some(i) = guides.iter().position(|(k, _)| *k == key) {
                let hit = guides.remove(i);
                let exe = hit.1.clone();
                guides.insert(0, hit);
                return Ok(exe);
            }
        }
        let GuideKey {
            pts: (ph, pw),
            box_net: [x0, y0, x1, y1],
            size,
        } = key;
        let mut g = Graph::new();
        let x = g.input(GUIDE_IN, &[ph, pw, 3])?;
        let c = g.crop2d("point_guide.crop", x, y0..y1, x0..x1)?;
        let r = g.resize_bicubic("point_guide.bicubic", c, size)?;
        g.output(GUIDE_OUT, r)?;
        let exe = Arc::new(Executable::compile(&self.device, &g, &self.cache.exec)?);
        let mut guides = lock(&self.cache.guides);
        guides.insert(0, (key, exe.clone()));
        guides.truncate(GUIDE_CACHE);
        Ok(exe)
    }
}

/// The point-guide graph's input (the global points of a view) and output.
const GUIDE_IN: &str = "pts";
const GUIDE_OUT: &str = "guide";

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, HeadType};
    use crate::network::LoadOptions;
    use huprior3r_core::Rng;

    fn tiny(device: &huprior3r_engine::device::Device) -> Network {
        let cfg = Config {
            enc_embed_dim: 32,
            enc_depth: 1,
            enc_num_heads: 2,
            dec_embed_dim: 32,
            dec_depth: 1,
            dec_num_heads: 2,
            mlp_ratio: 1,
            patch_size: 16,
            head_type: HeadType::Linear,
            img_size: (32, 32),
            rope_base: 100.0,
            prior: None,
            refine: false,
        };
        Network::random(device, cfg, 1, LoadOptions::default()).unwrap()
    }

    #[test]
    fn point_guides_compile_once_per_crop_and_the_cache_is_bounded() {
        let (_g, device) = huprior3r_engine::ops::cases::test_device();
        let net = tiny(&device);
        let pts = Rng::new(3).tensor(&[32, 48, 3], -2.0, 2.0);
        let a = net.point_guide(&pts, [4, 2, 40, 30], (48, 64)).unwrap();
        let exe = guide_of(&net, 0);
        let b = net.point_guide(&pts, [4, 2, 40, 30], (48, 64)).unwrap();
        assert_eq!(a.data, b.data);
        assert!(Arc::ptr_eq(&exe, &guide_of(&net, 0)), "the second call compiled again");
        // The crop and bicubic of the cached graph, on the CPU references.
        let mut g = Graph::new();
        let x = g.input(GUIDE_IN, &[32, 48, 3]).unwrap();
        let c = g.crop2d("crop", x, 2..30, 4..40).unwrap();
        let r = g.resize_bicubic("bicubic", c, (48, 64)).unwrap();
        g.output(GUIDE_OUT, r).unwrap();
        let want = g.run_reference(&[(GUIDE_IN, &pts)]).unwrap().remove(0).1;
        let err = a
            .data
            .iter()
            .zip(&want.data)
            .map(|(p, q)| (p - q).abs())
            .fold(0f32, f32::max);
        assert!(a.shape == [48, 64, 3] && err < 1e-5, "{:?} {err}", a.shape);
        for i in 0..GUIDE_CACHE + 2 {
            net.point_guide(&pts, [i, 0, i + 8, 8], (16, 16)).unwrap();
        }
        assert_eq!(lock(&net.cache.guides).len(), GUIDE_CACHE);
    }

    fn guide_of(net: &Network, i: usize) -> Arc<Executable> {
        lock(&net.cache.guides)[i].1.clone()
    }
}
