//! The pair walk of `reconstruct` (docs/pipeline.md §1.4): a list of directed pairs is read from
//! `OUT/cache` or run through the network in batches, each computed pair is cached, and every
//! prediction is handed on in list order (to the global aligner, or to one window's).

use std::path::Path;
use std::time::Instant;

use crate::error::Result;
use huprior3r_core::HostTensor;
use huprior3r_model::{Network, PairPriors};

pub(crate) fn cache_name(i: usize, j: usize) -> String {
    format!("pair_{i:05}_{j:05}.safetensors")
}

/// One pair's prediction: view 1's points and confidence, view 2's points (in view 1's frame)
/// and confidence.
pub(crate) type Prediction = [HostTensor; 4];

/// What the network needs of one frame: its input tensor and (with priors) the two prior point
/// maps at network resolution.
pub(crate) struct FrameInput {
    pub tensor: HostTensor,
    pub priors: Option<(HostTensor, HostTensor)>,
}

/// Where the pairs came from.
#[derive(Default)]
pub(crate) struct PairCounts {
    pub cached: usize,
    pub computed: usize,
    pub stale: usize,
    pub damaged: usize,
}

/// Runs (or reads from the cache) a list of pairs and hands each prediction to the aligner.
pub(crate) struct PairRunner<'a> {
    pub model: &'a Network,
    pub cache: &'a Path,
    pub hw: (usize, usize),
    pub batch_size: usize,
    pub key_of: &'a dyn Fn(usize, usize) -> String,
    pub bar: &'a indicatif::ProgressBar,
    pub counts: PairCounts,
    pub added: u64,
}

impl PairRunner<'_> {
    fn lookup(&mut self, i: usize, j: usize) -> Option<Prediction> {
        let path = self.cache.join(cache_name(i, j));
        match crate::pair_cache::read(&path, &(self.key_of)(i, j), self.hw) {
            crate::pair_cache::Lookup::Hit(p) => Some(p),
            crate::pair_cache::Lookup::Missing => None,
            crate::pair_cache::Lookup::Stale => {
                self.counts.stale += 1;
                self.bar.suspend(|| {
                    log::info!(
                        "{}: made from other inputs or options; recomputing pair ({i}, {j})",
                        path.display()
                    )
                });
                None
            }
            crate::pair_cache::Lookup::Damaged(why) => {
                self.counts.damaged += 1;
                self.bar
                    .suspend(|| log::warn!("{}: damaged ({why}); recomputing pair ({i}, {j})", path.display()));
                None
            }
        }
    }

    /// Walks `pairs` in order: a cached pair is fed at once; an uncached one starts a batch of up to
    /// `batch_size` consecutive uncached pairs (a cached pair met while gathering ends the batch and
    /// is fed right after it), run as one graph, cached, then fed in order. `slots` holds the
    /// frames' inputs; a frame a batch needs that is not there is loaded by `load` (in parallel
    /// for the batch's frames), so a window whose pairs are all cached decodes nothing.
    pub fn run(
        &mut self,
        pairs: &[(usize, usize)],
        slots: &mut [Option<FrameInput>],
        load: &(dyn Fn(usize) -> Result<FrameInput> + Sync),
        feed: &mut dyn FnMut(usize, usize, Prediction) -> Result<()>,
    ) -> Result<()> {
        let mut idx = 0;
        while idx < pairs.len() {
            let mut ready: Vec<((usize, usize), Prediction)> = Vec::new();
            let (i, j) = pairs[idx];
            idx += 1;
            if let Some(p) = self.lookup(i, j) {
                self.counts.cached += 1;
                ready.push(((i, j), p));
            } else {
                let mut batch = vec![(i, j)];
                let mut after = None;
                while batch.len() < self.batch_size && idx < pairs.len() {
                    let (i, j) = pairs[idx];
                    idx += 1;
                    match self.lookup(i, j) {
                        Some(p) => {
                            after = Some(((i, j), p));
                            break;
                        }
                        None => batch.push((i, j)),
                    }
                }
                let mut need: Vec<usize> = batch
                    .iter()
                    .flat_map(|&(i, j)| [i, j])
                    .filter(|&k| slots[k].is_none())
                    .collect();
                need.sort_unstable();
                need.dedup();
                let loaded = crate::parallel::parallel_map(need.len(), |q| load(need[q]));
                for (k, f) in need.into_iter().zip(loaded) {
                    slots[k] = Some(f?);
                }
                let input = |k: usize| slots[k].as_ref().expect("the batch's frames were loaded above");
                let pp: Vec<Option<PairPriors>> = batch
                    .iter()
                    .map(|&(i, j)| match (&input(i).priors, &input(j).priors) {
                        (Some(a), Some(b)) => Some(PairPriors {
                            pts_mono: [a.0.clone(), b.0.clone()],
                            pts_smpl: [a.1.clone(), b.1.clone()],
                        }),
                        _ => None,
                    })
                    .collect();
                let inputs: Vec<(&HostTensor, &HostTensor, Option<&PairPriors>)> = batch
                    .iter()
                    .zip(&pp)
                    .map(|(&(i, j), p)| (&input(i).tensor, &input(j).tensor, p.as_ref()))
                    .collect();
                let t_batch = Instant::now();
                let outs = self.model.pairs_batched(&inputs)?;
                self.bar
                    .suspend(|| log::debug!("pairs {batch:?}: {:.2} s", t_batch.elapsed().as_secs_f64()));
                for (&(i, j), o) in batch.iter().zip(outs) {
                    crate::pair_cache::write(
                        &self.cache.join(cache_name(i, j)),
                        &(self.key_of)(i, j),
                        (i, j),
                        [&o.pts3d, &o.conf, &o.pts3d_in_other_view, &o.conf2],
                    )?;
                    self.counts.computed += 1;
                    crate::out_dir::pause_point(&format!("cached-{}", self.counts.computed));
                    ready.push(((i, j), [o.pts3d, o.conf, o.pts3d_in_other_view, o.conf2]));
                }
                if let Some(a) = after {
                    self.counts.cached += 1;
                    ready.push(a);
                }
            }
            for ((i, j), p) in ready {
                feed(i, j, p)?;
                self.added += 1;
                self.bar.set_position(self.added);
                self.bar.set_message(format!(
                    "{} computed, {} cached",
                    self.counts.computed, self.counts.cached
                ));
            }
        }
        Ok(())
    }
}
