//! Size limits on everything read from disk, checked before the memory is taken: a file is
//! measured before it is read, an image's dimensions come from its header before its pixels are
//! decoded, and JSON and text inputs have a byte cap. A hostile or broken file is refused with an
//! error naming it instead of aborting the process on a failed allocation.

use std::io::Read;
use std::path::Path;

use image::{DynamicImage, ImageReader};

use crate::error::{Error, Result};

/// Refuse images above this many pixels (64 Mpx, 192 MiB of RGB8) rather than allocate them.
pub const MAX_PIXELS: usize = 1 << 26;

/// Refuses an empty image or one above [`MAX_PIXELS`], from its header's dimensions.
pub fn check_size(name: &str, w: usize, h: usize) -> Result<()> {
    if w == 0 || h == 0 {
        return Err(Error::input(name, format!("image is empty ({w}×{h} px)")));
    }
    if w.saturating_mul(h) > MAX_PIXELS {
        return Err(Error::input(
            name,
            format!(
                "image is {w}×{h} px ({:.0} Mpx), above the {} Mpx decode limit",
                (w as f64) * (h as f64) / 1e6,
                MAX_PIXELS >> 20
            ),
        ));
    }
    Ok(())
}

/// JSON inputs (focals, configs, dataset side files) larger than this are refused: the biggest
/// legitimate one, a per-frame focal table of a long video, is a few hundred KiB.
pub const MAX_JSON_BYTES: u64 = 16 << 20;

/// Text inputs (TUM trajectories, stamp lists, CSV) larger than this are refused.
pub const MAX_TEXT_BYTES: u64 = 256 << 20;

/// Image and depth files larger than this are refused before they are read (a 64 Mpx image, the
/// decode limit, is well under it even uncompressed).
pub const MAX_IMAGE_FILE_BYTES: u64 = 1 << 30;

/// NPY / NPZ arrays larger than this are refused before they are read (a 300-frame 640×480 f32
/// depth stack is 370 MB).
pub const MAX_ARRAY_FILE_BYTES: u64 = 4 << 30;

/// The `image` crate's decoders allocate at most this for one image (64 Mpx of 16-bit RGBA).
pub const MAX_DECODE_ALLOC: u64 = 512 << 20;

/// Reads `path` whole if it holds at most `cap` bytes; `what` says what the file is for in the
/// error. The size is checked from the metadata first and the read itself is bounded, so a file
/// that grows while it is read cannot take more.
pub fn read_capped(path: &Path, cap: u64, what: &str) -> Result<Vec<u8>> {
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = f.metadata().map_err(|e| Error::io(path, e))?;
    if meta.is_dir() {
        return Err(Error::input(
            path.display().to_string(),
            format!("is a folder, not a file ({what})"),
        ));
    }
    let too_big = |n: u64| {
        Error::input(
            path.display().to_string(),
            format!(
                "{what} file is {n} bytes, above the {} MiB limit for this kind of input",
                cap >> 20
            ),
        )
    };
    if meta.len() > cap {
        return Err(too_big(meta.len()));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    f.take(cap + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > cap {
        return Err(too_big(bytes.len() as u64));
    }
    Ok(bytes)
}

/// Reads a UTF-8 text file of at most `cap` bytes.
pub fn read_text_capped(path: &Path, cap: u64, what: &str) -> Result<String> {
    let bytes = read_capped(path, cap, what)?;
    String::from_utf8(bytes).map_err(|e| {
        Error::input(
            path.display().to_string(),
            format!("{what} file is not UTF-8 text ({e})"),
        )
    })
}

/// Reads and parses a JSON file of at most [`MAX_JSON_BYTES`].
pub fn read_json(path: &Path, what: &str) -> Result<serde_json::Value> {
    let text = read_text_capped(path, MAX_JSON_BYTES, what)?;
    serde_json::from_str(&text).map_err(|e| {
        Error::input(
            path.display().to_string(),
            format!("{what} file is not valid JSON: {e}"),
        )
    })
}

/// The limits every `image`-crate decode runs under: at most 64 Mpx of 16-bit RGBA allocated,
/// checked by the decoder from the header before it allocates.
pub fn image_limits() -> image::Limits {
    let mut l = image::Limits::default();
    l.max_image_width = Some(1 << 16);
    l.max_image_height = Some(1 << 16);
    l.max_alloc = Some(MAX_DECODE_ALLOC);
    l
}

/// Decodes an image file with the `image` crate under [`image_limits`] (the dimensions are
/// checked against [`MAX_PIXELS`] from the header first); errors name the file.
/// For the dataset and depth readers, which take the crate's pixel layouts as they are.
pub fn open_image(path: &Path) -> Result<DynamicImage> {
    let bytes = read_capped(path, MAX_IMAGE_FILE_BYTES, "image")?;
    decode_limited(&bytes, &path.display().to_string())
}

/// [`open_image`] on bytes already read; `name` names them in errors.
pub fn decode_limited(bytes: &[u8], name: &str) -> Result<DynamicImage> {
    let mut r = ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Error::input(name, format!("cannot read the image: {e}")))?;
    if r.format().is_none() {
        return Err(Error::input(name, "not an image (unrecognised file contents)"));
    }
    // the header's size first, with no limit, so the refusal can say what it declares
    r.no_limits();
    let (w, h) = r
        .into_dimensions()
        .map_err(|e| Error::input(name, format!("cannot read the image header: {e}")))?;
    check_size(name, w as usize, h as usize)?;
    let mut r = ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Error::input(name, format!("cannot read the image: {e}")))?;
    r.limits(image_limits());
    r.decode()
        .map_err(|e| Error::input(name, format!("cannot decode the image: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn caps_refuse_big_files_by_name() {
        let d = std::env::temp_dir().join(format!("huprior3r-limits-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("big.json");
        std::fs::write(&p, vec![b' '; 2048]).unwrap();
        let e = read_capped(&p, 1024, "focals").unwrap_err().to_string();
        assert!(e.contains("big.json") && e.contains("2048 bytes"), "{e}");
        assert_eq!(read_capped(&p, 4096, "focals").unwrap().len(), 2048);
        let e = read_json(&d, "focals").unwrap_err().to_string();
        assert!(e.contains("is a folder"), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }
}
