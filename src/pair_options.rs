//! How a pair runs: [`PairOptions`] (intermediates, image size, refinement mode and parameters,
//! prior options) and [`RefineMode`]. Their own module so that both the pair job and the
//! refinement it calls read them without importing each other.

use crate::error::{Error, Result};
use crate::prior_job::PriorOptions;
use huprior3r_geometry::refine_geom::RefineParams;
use huprior3r_model::Network;

/// `--refine`: the trigger of docs/model.md §13, forced, or off.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RefineMode {
    /// Refine when both views trigger (mask box area fraction and pixel count).
    #[default]
    Auto,
    /// Always refine (a view without a body is an error).
    On,
    /// Never refine.
    Off,
}

impl RefineMode {
    /// `auto`, `on` or `off`.
    pub fn parse(s: &str) -> Result<RefineMode> {
        match s {
            "auto" => Ok(RefineMode::Auto),
            "on" => Ok(RefineMode::On),
            "off" => Ok(RefineMode::Off),
            o => Err(Error::Usage(format!("--refine `{o}`: expected auto, on or off"))),
        }
    }
}

/// How a pair runs. `Default` is the CLI's default; set fields or use the builder methods.
#[derive(Clone, Debug, Default)]
#[non_exhaustive]
pub struct PairOptions {
    /// Also return (and write) the encoder output and every decoder layer's output of both views.
    pub dump_intermediates: bool,
    /// Preprocessing size; `None`: the model's `img_size` (224 selects the square-crop rule).
    pub image_size: Option<usize>,
    /// Whether the human-centric refinement runs (models with a refinement network, with priors).
    pub refine: RefineMode,
    /// The refinement's trigger, crop margin and paste-back dilation.
    pub refine_params: RefineParams,
    /// How depth files are read and aligned into priors.
    pub prior: PriorOptions,
}

impl PairOptions {
    /// Sets [`PairOptions::dump_intermediates`].
    pub fn dump_intermediates(mut self, on: bool) -> Self {
        self.dump_intermediates = on;
        self
    }
    /// Sets [`PairOptions::image_size`].
    pub fn image_size(mut self, size: usize) -> Self {
        self.image_size = Some(size);
        self
    }
    /// Sets [`PairOptions::refine`].
    pub fn refine(mut self, mode: RefineMode) -> Self {
        self.refine = mode;
        self
    }
    /// Sets [`PairOptions::refine_params`].
    pub fn refine_params(mut self, p: RefineParams) -> Self {
        self.refine_params = p;
        self
    }
    /// Sets [`PairOptions::prior`].
    pub fn prior(mut self, p: PriorOptions) -> Self {
        self.prior = p;
        self
    }
    /// The preprocessing size for `model`.
    pub fn size_for(&self, model: &Network) -> usize {
        self.image_size.unwrap_or(model.cfg.img_size.0)
    }
}
