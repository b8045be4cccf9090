//! Image → network input, exactly as DUSt3R's `load_images` does it (docs/model.md §2.1).
//!
//! Steps: decode (PNG/JPEG) → apply the EXIF orientation (PIL `exif_transpose`) → RGB8
//! (PIL `convert('RGB')`: alpha is dropped, grey is replicated; bit-identical to Pillow, see
//! [`crate::decode`]) → resize → centre crop →
//! `x = (p/255 − 0.5)/0.5` per channel, channels-last `[H, W, 3]` f32 in RGB order.
//!
//! Resize rule (`_resize_pil_image`): with `L` the target long edge and `S = max(W, H)`,
//! `new = (round(W·L/S), round(H·L/S))` (Python `round`, ties to even); Lanczos3 when `S > L`,
//! bicubic (Catmull-Rom, PIL's `a = −0.5`) otherwise, and no resampling at all when the size is
//! unchanged (PIL returns a copy, so the tensor is bit-exact). `size == 224` sets
//! `L = round(224·max(W/H, H/W))` and crops a centred square of side `2·min(W//2, H//2)`; any
//! other `size` sets `L = size` and crops `halfw = ((2·cx)//16)·8`, `halfh = ((2·cy)//16)·8`
//! about `(cx, cy) = (W//2, H//2)`, with `halfh = 3·halfw/4` when the resized image is square.
//!
//! Resampling is Pillow's own fixed-point algorithm ([`crate::pil_resize`]), so the cropped pixels
//! are byte-identical to `load_images`' at every size; only the cropped region is computed.
//!
//! Errors: every failure is one [`Error::Input`] naming the file (or [`Error::Io`] when the file
//! cannot be read): unrecognised format, undecodable or truncated data, and images whose crop is
//! empty, under 16 px, or not a multiple of 16 px in either dimension (the patch embed needs
//! multiples of 16). Nothing here panics on bad input.

use std::path::Path;

use image::RgbImage;

use crate::error::{Error, Result};
use crate::pil_resize::{resize_crop_rgb8, Crop, PilFilter};
use huprior3r_core::HostTensor;
pub use huprior3r_geometry::frame_size::target_size;

/// Refuse resizes above this many pixels (64 Mpx, 192 MiB of RGB8) rather than allocate them.
const MAX_RESIZED_PIXELS: usize = crate::decode::MAX_PIXELS;

/// The network input of one image.
#[derive(Clone, Debug, PartialEq)]
pub struct Preprocessed {
    /// `[H, W, 3]` channels-last f32, `x = (p/255 − 0.5)/0.5`, RGB.
    pub tensor: HostTensor,
    /// `(H, W)` of the cropped image (DUSt3R's `true_shape`).
    pub true_shape: (usize, usize),
    /// `(W, H)` of the decoded image after EXIF orientation, before resizing.
    pub original: (usize, usize),
}

/// Preprocess a decoded RGB image (errors name it `image`). See the module docs for the rule.
pub fn preprocess_rgb(img: &RgbImage, size: usize) -> Result<Preprocessed> {
    preprocess_named(img, size, "image")
}

pub(crate) fn preprocess_named(img: &RgbImage, size: usize, name: &str) -> Result<Preprocessed> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if size < 16 {
        return Err(Error::input(
            name,
            format!("image size {size} is below the 16 px patch size"),
        ));
    }
    if w == 0 || h == 0 {
        return Err(Error::input(name, format!("image is empty ({w}×{h} px)")));
    }
    let ((rw, rh), (l, t, r, b)) = target_size(w, h, size);
    let (cw, ch) = (r - l, b - t);
    if rw == 0 || rh == 0 || cw < 16 || ch < 16 {
        return Err(Error::input(
            name,
            format!(
                "image too small: {w}×{h} px resizes to {rw}×{rh} and crops to {cw}×{ch}, \
                 below the 16 px minimum in at least one dimension (size {size})"
            ),
        ));
    }
    if rw.saturating_mul(rh) > MAX_RESIZED_PIXELS {
        // The 224 rule scales the short side to ~224, so a sliver would become enormous.
        return Err(Error::input(
            name,
            format!("{w}×{h} px would resize to {rw}×{rh} (size {size}); the aspect ratio is too extreme"),
        ));
    }
    if cw % 16 != 0 || ch % 16 != 0 {
        return Err(Error::input(
            name,
            format!(
                "{w}×{h} px resizes to {rw}×{rh} and crops to {cw}×{ch}, which is not a multiple \
                 of the 16 px patch size (size {size}); try another image size"
            ),
        ));
    }
    // `_resize_pil_image`: Lanczos when the long side shrinks (the resized long side is the long edge).
    let filter = PilFilter::for_sizes((w, h), (rw, rh));
    let crop = Crop {
        left: l,
        top: t,
        right: r,
        bottom: b,
    };
    let pixels = resize_crop_rgb8(img.as_raw(), (w, h), (rw, rh), filter, crop)?;
    Ok(Preprocessed {
        tensor: HostTensor::new(&[ch, cw, 3], normalise(&pixels))?,
        true_shape: (ch, cw),
        original: (w, h),
    })
}

/// Decodes an image file (EXIF orientation applied, RGB8) without preprocessing it.
pub fn decode_image(path: &Path) -> Result<RgbImage> {
    let name = path.display().to_string();
    let bytes = crate::limits::read_capped(path, crate::limits::MAX_IMAGE_FILE_BYTES, "image")?;
    crate::decode::decode_image_bytes(&bytes, &name)
}

/// `ToTensor` then `Normalize(0.5, 0.5)`: `x = (p/255 − 0.5)/0.5` in f32, as torchvision computes it.
fn normalise(pixels: &[u8]) -> Vec<f32> {
    pixels.iter().map(|&p| (p as f32 / 255.0 - 0.5) / 0.5).collect()
}

/// The refinement crop input (docs/model.md §13): `img[y0..y1, x0..x1]` at original resolution
/// resized to exactly `(w, h)` with the image rule of docs/model.md §2.1 (Lanczos when the long side
/// shrinks, bicubic otherwise), normalised as [`load_image`] does. Returns `[h, w, 3]`.
pub fn crop_resize_normalised(
    img: &RgbImage,
    [x0, y0, x1, y1]: [usize; 4],
    (w, h): (usize, usize),
) -> Result<HostTensor> {
    let (iw, ih) = (img.width() as usize, img.height() as usize);
    if x0 >= x1 || y0 >= y1 || x1 > iw || y1 > ih || w == 0 || h == 0 {
        return Err(Error::input(
            "crop box",
            format!("box [{x0}, {y0}, {x1}, {y1}) is empty or outside the {iw}×{ih} image (target {w}×{h})"),
        ));
    }
    let (cw, ch) = (x1 - x0, y1 - y0);
    let mut crop = Vec::with_capacity(cw * ch * 3);
    for row in img.as_raw().chunks_exact(iw * 3).take(y1).skip(y0) {
        crop.extend_from_slice(&row[x0 * 3..x1 * 3]);
    }
    // `Image.crop(box).resize((w, h), filter)`: the crop's own borders clamp the filter taps.
    let pixels = resize_crop_rgb8(
        &crop,
        (cw, ch),
        (w, h),
        PilFilter::for_sizes((cw, ch), (w, h)),
        Crop::whole((w, h)),
    )?;
    Ok(HostTensor::new(&[h, w, 3], normalise(&pixels))?)
}

/// Decode a PNG or JPEG file and preprocess it for a network of image size `size`.
/// The EXIF orientation (JPEG APP1 or PNG eXIf) is applied before anything else.
pub fn load_image(path: &Path, size: usize) -> Result<Preprocessed> {
    preprocess_named(&decode_image(path)?, size, &path.display().to_string())
}
