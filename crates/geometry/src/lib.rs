//! huprior3r-geometry: the CPU geometry of the pipeline, with no GPU anywhere below it.
//!
//! - [`frame_size`]: the network input size rule (resize and crop of a frame);
//! - [`cv_resize`]: `cv2.resize` on float maps, bit-exact (the prior maps are resized with it);
//! - [`prior`]: the human prior — SMPL depth aligned to the mono depth by RANSAC, both turned into
//!   point maps;
//! - [`refine_geom`]: where the refinement crops sit in the original frame and how their points
//!   are pasted back;
//! - [`align`]: pair graphs and global alignment of the pairwise point maps into one scene.

#![warn(missing_docs)]

pub mod align;
pub mod cv_resize;
pub mod error;
pub mod frame_size;
pub mod prior;
pub mod refine_geom;

pub use error::{Error, Result};
