//! One input image, decoded once: its original RGB pixels (what the refinement crops), its network
//! tensor (what the trunk sees) and the pixel mapping between them (resize, then crop). Every job
//! that reads an image builds one [`Frame`] and hands it on, so no file is read or decoded twice.

use std::path::Path;

use image::RgbImage;

use crate::error::Result;
use crate::preprocess::{decode_image, preprocess_named, Preprocessed};
use huprior3r_core::HostTensor;
use huprior3r_geometry::frame_size::target_size;

/// How network pixels relate to original pixels: the image is resized to `resized` (W, H), then
/// `crop` = `[left, top, right, bottom)` (in resized pixels) is cut out (docs/model.md §2.1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PixelMapping {
    /// The preprocessing size (the long edge, or 224's square-crop rule).
    pub size: usize,
    /// `(W, H)` of the resized image, before the crop.
    pub resized: (usize, usize),
    /// `[left, top, right, bottom)` of the crop in resized pixels.
    pub crop: [usize; 4],
}

/// A decoded image and its network input.
#[derive(Clone, Debug)]
pub struct Frame {
    /// What errors and metadata call it (the file's path as given).
    pub name: String,
    /// RGB8 pixels after the EXIF orientation, at the original resolution.
    pub rgb: RgbImage,
    /// The network tensor, its `true_shape` and the original `(W, H)`.
    pub net: Preprocessed,
    /// Original → network pixels.
    pub mapping: PixelMapping,
}

impl Frame {
    /// Reads and decodes the image file at `path` (PNG or JPEG, EXIF orientation applied) and
    /// preprocesses it for image size `size`.
    ///
    /// ```
    /// # fn main() -> huprior3r::Result<()> {
    /// let f = huprior3r::Frame::open("tests/fixtures/dust3r_tiny_linear/imgA.png".as_ref(), 64)?;
    /// assert_eq!(f.net.tensor.shape, [f.net.true_shape.0, f.net.true_shape.1, 3]);
    /// # Ok(())
    /// # }
    /// ```
    pub fn open(path: &Path, size: usize) -> Result<Frame> {
        let name = path.display().to_string();
        let rgb = decode_image(path)?;
        Frame::from_rgb(rgb, name, size)
    }

    /// A frame from pixels already decoded; `name` is what errors and metadata call it.
    pub fn from_rgb(rgb: RgbImage, name: impl Into<String>, size: usize) -> Result<Frame> {
        let name = name.into();
        let net = preprocess_named(&rgb, size, &name)?;
        let (w, h) = net.original;
        let (resized, (l, t, r, b)) = target_size(w, h, size);
        Ok(Frame {
            name,
            rgb,
            net,
            mapping: PixelMapping {
                size,
                resized,
                crop: [l, t, r, b],
            },
        })
    }

    /// `(W, H)` of the original image.
    pub fn original(&self) -> (usize, usize) {
        self.net.original
    }

    /// `(H, W)` at network resolution (DUSt3R's `true_shape`).
    pub fn true_shape(&self) -> (usize, usize) {
        self.net.true_shape
    }

    /// The network input, `[H, W, 3]`.
    pub fn tensor(&self) -> &HostTensor {
        &self.net.tensor
    }
}
