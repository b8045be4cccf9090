//! What goes into the network's graphs and what comes out: the host-side inputs of a pair
//! ([`PairPriors`], [`RefineInputs`]) checked against the model and assembled into named graph
//! inputs, and the graph outputs split by their [`PortName`] into [`PairOutput`] /
//! [`GlobalPass`].

use std::collections::BTreeMap;

use huprior3r_core::HostTensor;

use crate::config::Fusion;
use crate::error::{Error, Result};
use crate::network::{check_batch, Network};
use crate::ports::{Dump, Port, PortName, Scope};

/// The network priors of one pair: the per-view prior maps the network's prior branch reads
/// (Align3R / HuPrior3R), at network resolution, channels-last `[H, W, 3]` (normalised as
/// docs/model.md §11; SMPL zero outside the body).
#[derive(Clone, Debug)]
pub struct PairPriors {
    /// The mono-depth point map of each view (graph inputs `view{V}.pts_mono`).
    pub pts_mono: [HostTensor; 2],
    /// The SMPL point map of each view (`view{V}.pts_smpl`); unused by `fusion = none`
    /// (Align3R).
    pub pts_smpl: [HostTensor; 2],
}

/// The refinement pass's own inputs per view: the crop's image and network priors (graph
/// inputs `crop.view{V}.img`, `.pts_mono`, `.pts_smpl`) and the global points resampled to the
/// crop (`crop.view{V}.pts_point`, see [`Network::point_guide`]), all `[H, W, 3]`, plus the
/// global pass's scene tokens ([`GlobalPass::scene`]).
#[derive(Clone, Debug)]
pub struct RefineInputs {
    /// The crops' normalised images.
    pub img: [HostTensor; 2],
    /// The crops' network priors.
    pub priors: PairPriors,
    /// The point guides.
    pub pts_point: [HostTensor; 2],
}

/// A global pass that kept what refinement needs.
#[derive(Clone, Debug)]
pub struct GlobalPass {
    /// The pair's outputs, as [`Network::pair_with_priors`] gives them.
    pub out: PairOutput,
    /// `scene[v][i]` = view v's decoder stream right after injection point i, `[N, Cd]`.
    pub scene: [Vec<HostTensor>; 2],
}

/// One pair's results (docs/model.md §8), channels-last.
#[derive(Clone, Debug)]
pub struct PairOutput {
    /// View 1's points in view 1's frame, `[H1, W1, 3]`.
    pub pts3d: HostTensor,
    /// View 1's confidence `[H1, W1]` (≥ 1).
    pub conf: HostTensor,
    /// View 2's points in view 1's frame, `[H2, W2, 3]`.
    pub pts3d_in_other_view: HostTensor,
    /// View 2's confidence `[H2, W2]`.
    pub conf2: HostTensor,
    /// With `dump`: the encoder output and every decoder layer's output of both views, named as in
    /// the golden data (`view1.enc.out`, `view2.dec.block0`, …; `viewV.head.raw` is `[4, H, W]`).
    pub intermediates: Vec<(String, HostTensor)>,
}

/// The name prefix of slot `k` in a graph of `batch` pairs: `""` for a single pair, else `b{k}.`
/// ([`Scope::slot`]).
pub fn batch_prefix(batch: usize, k: usize) -> String {
    Scope::slot(batch, k).prefix()
}

/// A graph's named inputs, typed.
pub(crate) type Feed<'a> = Vec<(PortName, &'a HostTensor)>;

/// A graph's inputs, checked against the model: the two views' shapes `(H, W)` and the inputs.
pub(crate) struct Checked<'a> {
    /// View 1's shape.
    pub s1: (usize, usize),
    /// View 2's shape.
    pub s2: (usize, usize),
    /// The inputs.
    pub feed: Feed<'a>,
}

/// The names and tensors of a feed, for a run.
pub(crate) fn named<'a>(feed: &Feed<'a>) -> Vec<(String, &'a HostTensor)> {
    feed.iter().map(|(p, t)| (p.name(), *t)).collect()
}

/// `[(name, t)]` as the engine's `[(&str, &HostTensor)]`.
pub(crate) fn refs<'a>(named: &'a [(String, &'a HostTensor)]) -> Vec<(&'a str, &'a HostTensor)> {
    named.iter().map(|(n, t)| (n.as_str(), *t)).collect()
}

fn image_shape(what: &str, t: &HostTensor) -> Result<(usize, usize)> {
    match t.shape.as_slice() {
        &[h, w, 3] => Ok((h, w)),
        s => Err(Error::input(
            what,
            format!("expected a normalised RGB image [H, W, 3], got shape {s:?}"),
        )),
    }
}

impl Network {
    /// Checks a pair's images and network priors against the model; the pair graph's inputs in
    /// [`Scope::Pair`] (errors name them so).
    pub(crate) fn pair_feed<'a>(
        &self,
        img1: &'a HostTensor,
        img2: &'a HostTensor,
        priors: Option<&'a PairPriors>,
    ) -> Result<Checked<'a>> {
        let port = |v, port| PortName::new(Scope::Pair, v, port);
        let s1 = image_shape(&port(0, Port::Image).name(), img1)?;
        let s2 = image_shape(&port(1, Port::Image).name(), img2)?;
        let mut feed = vec![(port(0, Port::Image), img1), (port(1, Port::Image), img2)];
        match (&self.prior_branch, priors) {
            (None, None) => {}
            (None, Some(_)) => {
                return Err(Error::input(
                    "priors",
                    "this model has no depth-prior branch (a DUSt3R / MonST3R checkpoint); run it without priors",
                ))
            }
            (Some(pb), None) => {
                return Err(Error::input(
                    "priors",
                    format!(
                        "this {} model (fusion `{}`) needs its priors: a mono-depth point map{} per view",
                        if pb.cfg.fusion == Fusion::None && pb.cfg.pm_depth == 0 {
                            "Align3R"
                        } else {
                            "HuPrior3R"
                        },
                        pb.cfg.fusion.name(),
                        if pb.cfg.fusion == Fusion::None {
                            ""
                        } else {
                            " and an SMPL point map"
                        }
                    ),
                ))
            }
            (Some(pb), Some(pr)) => {
                let mut maps = vec![(Port::PtsMono, &pr.pts_mono)];
                if pb.reads_smpl() {
                    maps.push((Port::PtsSmpl, &pr.pts_smpl));
                }
                for (p, ts) in maps {
                    for (v, s) in [s1, s2].into_iter().enumerate() {
                        let t = &ts[v];
                        if t.shape != [s.0, s.1, 3] {
                            return Err(Error::input(
                                port(v, p).name(),
                                format!("shape {:?}, the view's image needs [{}, {}, 3]", t.shape, s.0, s.1),
                            ));
                        }
                        feed.push((port(v, p), t));
                    }
                }
            }
        }
        Ok(Checked { s1, s2, feed })
    }

    /// Checks images and network priors against the model; the named graph inputs (also what a
    /// profile of [`Network::executable`] needs).
    #[allow(clippy::type_complexity)]
    pub fn pair_inputs<'a>(
        &self,
        img1: &'a HostTensor,
        img2: &'a HostTensor,
        priors: Option<&'a PairPriors>,
    ) -> Result<((usize, usize), (usize, usize), Vec<(&'static str, &'a HostTensor)>)> {
        let Checked { s1, s2, feed } = self.pair_feed(img1, img2, priors)?;
        let named = feed
            .into_iter()
            .map(|(p, t)| {
                let name = p
                    .static_name()
                    .ok_or_else(|| Error::Graph(format!("`{}` is no pair input", p.name())))?;
                Ok((name, t))
            })
            .collect::<Result<_>>()?;
        Ok((s1, s2, named))
    }

    /// Checks every pair of a batch (errors name the pair's index) and that all pairs share one
    /// pair of shapes; the inputs of a batched graph, slot k in [`Scope::slot`]`(batch, k)`.
    #[allow(clippy::type_complexity)]
    pub(crate) fn batched_feed<'a>(
        &self,
        pairs: &[(&'a HostTensor, &'a HostTensor, Option<&'a PairPriors>)],
    ) -> Result<Checked<'a>> {
        let b = pairs.len();
        check_batch(b)?;
        let mut shapes = None;
        let mut feed = Vec::new();
        for (k, &(img1, img2, priors)) in pairs.iter().enumerate() {
            let Checked { s1, s2, feed: inputs } = self.pair_feed(img1, img2, priors).map_err(|e| match e {
                Error::Input { name, msg } => Error::Input {
                    name: format!("batch pair {k}: {name}"),
                    msg,
                },
                e => Error::Batch {
                    pair: k,
                    source: Box::new(e),
                },
            })?;
            match shapes {
                None => shapes = Some((s1, s2)),
                Some((a, c)) if (a, c) != (s1, s2) => {
                    return Err(Error::input(
                        format!("batch pair {k}"),
                        format!(
                            "views of {}×{} and {}×{} (W×H), pair 0's are {}×{} and {}×{}: one batch runs one graph, so all its pairs need the same shapes",
                            s1.1, s1.0, s2.1, s2.0, a.1, a.0, c.1, c.0
                        ),
                    ))
                }
                Some(_) => {}
            }
            let scope = Scope::slot(b, k);
            feed.extend(inputs.into_iter().map(|(p, t)| (PortName { scope, ..p }, t)));
        }
        let (s1, s2) = shapes.ok_or_else(|| Error::Graph("empty batch".into()))?;
        Ok(Checked { s1, s2, feed })
    }

    /// Checks every pair of a batch (errors name the pair's index) and that all pairs share one
    /// pair of shapes; the named inputs of [`Network::batched_executable`] (slot k's names
    /// prefixed by [`batch_prefix`]).
    #[allow(clippy::type_complexity)]
    pub fn batched_inputs<'a>(
        &self,
        pairs: &[(&'a HostTensor, &'a HostTensor, Option<&'a PairPriors>)],
    ) -> Result<((usize, usize), (usize, usize), Vec<(String, &'a HostTensor)>)> {
        let Checked { s1, s2, feed } = self.batched_feed(pairs)?;
        Ok((s1, s2, named(&feed)))
    }

    /// The refinement graph's inputs (checked): the crop images and network priors in
    /// [`Scope::Crop`], the point guides `crop.view{V}.pts_point`, and the scene tokens
    /// `view{V}.scene.{i}`, i = 1..=n_pc (the ones `ref.cross` reads).
    #[allow(clippy::type_complexity)]
    pub(crate) fn refine_feed<'a>(&self, global: &'a GlobalPass, inputs: &'a RefineInputs) -> Result<Checked<'a>> {
        self.refine_branch()?;
        let Checked { s1, s2, feed: crop } = self.pair_feed(&inputs.img[0], &inputs.img[1], Some(&inputs.priors))?;
        let mut feed: Feed = crop
            .into_iter()
            .map(|(p, t)| {
                (
                    PortName {
                        scope: Scope::Crop,
                        ..p
                    },
                    t,
                )
            })
            .collect();
        for (v, s) in [s1, s2].into_iter().enumerate() {
            let port = PortName::new(Scope::Crop, v, Port::PtsPoint);
            if inputs.pts_point[v].shape != [s.0, s.1, 3] {
                return Err(Error::input(
                    port.name(),
                    format!(
                        "shape {:?}, the crop needs [{}, {}, 3]",
                        inputs.pts_point[v].shape, s.0, s.1
                    ),
                ));
            }
            feed.push((port, &inputs.pts_point[v]));
        }
        let n_pc = self.cfg.n_pc();
        for v in 0..2 {
            if global.scene[v].len() != n_pc + 1 {
                return Err(Error::input(
                    format!("{}scene", Scope::Pair.view(v)),
                    format!(
                        "{} scene token sets, the model needs {}",
                        global.scene[v].len(),
                        n_pc + 1
                    ),
                ));
            }
            for (i, t) in global.scene[v].iter().enumerate().skip(1) {
                feed.push((PortName::new(Scope::Pair, v, Port::Scene(i)), t));
            }
        }
        Ok(Checked { s1, s2, feed })
    }

    /// The refinement graph's named inputs (checked), for [`Network::refine_executable`]: the
    /// crop images and network priors under `crop.`, the point guides `crop.view{V}.pts_point`,
    /// and the scene tokens `view{V}.scene.{i}`, i = 1..=n_pc (the ones `ref.cross` reads).
    #[allow(clippy::type_complexity)]
    pub fn refine_inputs<'a>(
        &self,
        global: &'a GlobalPass,
        inputs: &'a RefineInputs,
    ) -> Result<((usize, usize), (usize, usize), Vec<(String, &'a HostTensor)>)> {
        let Checked { s1, s2, feed } = self.refine_feed(global, inputs)?;
        Ok((s1, s2, named(&feed)))
    }
}

/// A graph's outputs, named by their ports.
pub(crate) type Outputs = Vec<(PortName, String, HostTensor)>;

/// Reads every output name back as a port (each output of the network's graphs is one).
pub(crate) fn parse_outputs(outs: Vec<(String, HostTensor)>) -> Result<Outputs> {
    outs.into_iter()
        .map(|(name, t)| match PortName::parse(&name) {
            Some(p) => Ok((p, name, t)),
            None => Err(Error::Graph(format!("output `{name}` is no port of the pair network"))),
        })
        .collect()
}

/// One pair's outputs split by port.
pub(crate) struct Split {
    /// The outputs of [`Port::Out`] and the dumps.
    pub out: PairOutput,
    /// The [`Port::Scene`] outputs of each view, by index.
    pub scene: [BTreeMap<usize, HostTensor>; 2],
}

/// Splits the `[H, W, 4]` post-processed maps into points and confidence; converts the dumped
/// `head.raw` maps to the golden layout `[4, H, W]`; sets the scene tokens apart.
pub(crate) fn split_outputs(outs: Outputs) -> Result<Split> {
    let mut pts = [None, None];
    let mut conf = [None, None];
    let mut scene = [BTreeMap::new(), BTreeMap::new()];
    let mut intermediates = Vec::new();
    for (port, name, t) in outs {
        let v = port.view;
        match port.port {
            Port::Out => {
                let (h, w) = (t.shape[0], t.shape[1]);
                let mut p = Vec::with_capacity(h * w * 3);
                let mut c = Vec::with_capacity(h * w);
                for px in t.data.chunks_exact(4) {
                    p.extend_from_slice(&px[..3]);
                    c.push(px[3]);
                }
                pts[v] = Some(HostTensor::new(&[h, w, 3], p)?);
                conf[v] = Some(HostTensor::new(&[h, w], c)?);
            }
            Port::Scene(i) => {
                scene[v].insert(i, t);
            }
            Port::Dump(Dump::HeadRaw) => {
                let (h, w, c) = (t.shape[0], t.shape[1], t.shape[2]);
                let mut d = vec![0f32; t.numel()];
                for y in 0..h {
                    for x in 0..w {
                        for k in 0..c {
                            d[(k * h + y) * w + x] = t.data[(y * w + x) * c + k];
                        }
                    }
                }
                intermediates.push((name, HostTensor::new(&[c, h, w], d)?));
            }
            Port::Dump(_) => intermediates.push((name, t)),
            Port::Image | Port::PtsMono | Port::PtsSmpl | Port::PtsPoint => {
                return Err(Error::Graph(format!("`{name}` is an input, not an output")))
            }
        }
    }
    let missing = || Error::Graph("pair graph lacks its view outputs".into());
    let [p1, p2] = pts;
    let [c1, c2] = conf;
    Ok(Split {
        out: PairOutput {
            pts3d: p1.ok_or_else(missing)?,
            conf: c1.ok_or_else(missing)?,
            pts3d_in_other_view: p2.ok_or_else(missing)?,
            conf2: c2.ok_or_else(missing)?,
            intermediates,
        },
        scene,
    })
}
