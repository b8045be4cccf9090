//! Image file → RGB8, bit-identical to what DUSt3R's `load_images` gets from Pillow:
//! `PIL.ImageOps.exif_transpose(PIL.Image.open(path)).convert('RGB')`.
//!
//! JPEG goes through libjpeg-turbo (the decoder Pillow wraps) with Pillow's settings: accurate
//! integer IDCT (`JDCT_ISLOW`) and fancy chroma upsampling, straight to RGB; greyscale is
//! replicated, CMYK/YCCK is inverted (Pillow's Adobe `CMYK;I` rawmode) and converted with
//! Pillow's `cmyk2rgb` integer formula. Any libjpeg warning (a truncated or damaged scan) is an
//! error, where Pillow would raise "image file is truncated" or silently decode the damage.
//! PNG goes through the `image` crate and is then converted like Pillow's `convert('RGB')`: alpha
//! is dropped (not composited), palette and tRNS expand to their colours, 1/2/4-bit samples scale
//! to 0..255, 16-bit colour keeps the high byte, and 16-bit grey (Pillow mode `I;16`) clips each
//! value to 255.
//!
//! The orientation is the EXIF Orientation tag (JPEG APP1 `Exif`, PNG `eXIf` before or after the
//! pixels), or when that tag is missing the XMP `tiff:Orientation` Pillow also reads; values other
//! than 1–8 or damaged EXIF mean no transform. Images above [`MAX_PIXELS`] are refused from their header, before the pixel
//! buffer is allocated. Every failure is one [`Error::Input`] naming the file.

use std::io::Cursor;

use image::codecs::png::PngDecoder;
use image::metadata::Orientation;
use image::{DynamicImage, ImageDecoder, RgbImage};

use crate::error::{Error, Result};

use crate::limits::check_size;
pub use crate::limits::MAX_PIXELS;

/// Decode a PNG or JPEG by content (not by extension), apply the orientation, convert to RGB8.
/// `name` is only used in error messages.
pub fn decode_image_bytes(bytes: &[u8], name: &str) -> Result<RgbImage> {
    if bytes.is_empty() {
        return Err(Error::input(name, "file is empty, not an image"));
    }
    if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        decode_jpeg(bytes, name)
    } else if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        decode_png(bytes, name)
    } else {
        Err(unsupported_format(bytes, name))
    }
}

/// The error for bytes that are neither PNG nor JPEG, naming the format when it is known.
fn unsupported_format(bytes: &[u8], name: &str) -> Error {
    match image::guess_format(bytes) {
        Ok(f) => Error::input(name, format!("{f:?} images are not supported (PNG or JPEG expected)")),
        Err(_) => Error::input(name, "not a PNG or JPEG image (unrecognised file contents)"),
    }
}

/// The `(W, H)` an image file's header declares (before the EXIF orientation), checked against
/// [`MAX_PIXELS`], without decoding its pixels: what a job checks of every input image before it
/// opens the device or writes anything.
pub fn probe_image_bytes(bytes: &[u8], name: &str) -> Result<(usize, usize)> {
    if bytes.is_empty() {
        return Err(Error::input(name, "file is empty, not an image"));
    }
    let (w, h) = if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        let mut dec = turbojpeg::Decompressor::new()
            .map_err(|e| Error::input(name, format!("cannot start the JPEG decoder ({e})")))?;
        let header = dec
            .read_header(bytes)
            .map_err(|e| Error::input(name, format!("cannot read the JPEG header (libjpeg-turbo: {e})")))?;
        (header.width, header.height)
    } else if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        let dec = PngDecoder::new(Cursor::new(bytes))
            .map_err(|e| Error::input(name, format!("cannot read the PNG header (damaged?): {e}")))?;
        let (w, h) = dec.dimensions();
        (w as usize, h as usize)
    } else {
        return Err(unsupported_format(bytes, name));
    };
    check_size(name, w, h)?;
    Ok((w, h))
}

/// [`probe_image_bytes`] of a file (read under [`crate::limits::MAX_IMAGE_FILE_BYTES`]).
pub fn probe_image(path: &std::path::Path) -> Result<(usize, usize)> {
    let bytes = crate::limits::read_capped(path, crate::limits::MAX_IMAGE_FILE_BYTES, "image")?;
    probe_image_bytes(&bytes, &path.display().to_string())
}

fn decode_jpeg(bytes: &[u8], name: &str) -> Result<RgbImage> {
    let meta = jpeg_metadata(bytes);
    if !meta.complete {
        // Pillow refuses these ("image file is truncated"); libjpeg alone would pad the scan with grey.
        return Err(Error::input(
            name,
            "JPEG file is truncated (no end-of-image marker after the last scan)",
        ));
    }
    let tj_err = |what: &str, e: turbojpeg::Error| {
        let msg = match e {
            turbojpeg::Error::TurboJpegError(m) => m,
            other => other.to_string(),
        };
        let kind = if msg.contains("Premature end") {
            "JPEG file is truncated"
        } else {
            what
        };
        Error::input(name, format!("{kind} (libjpeg-turbo: {msg})"))
    };
    // A fresh handle has TurboJPEG's defaults, which are Pillow's: no FASTDCT, no FASTUPSAMPLE.
    let mut dec = turbojpeg::Decompressor::new().map_err(|e| tj_err("cannot start the JPEG decoder", e))?;
    let header = dec
        .read_header(bytes)
        .map_err(|e| tj_err("cannot read the JPEG header", e))?;
    let (w, h) = (header.width, header.height);
    check_size(name, w, h)?;
    let cmyk = matches!(
        header.colorspace,
        turbojpeg::Colorspace::CMYK | turbojpeg::Colorspace::YCCK
    );
    let format = if cmyk {
        turbojpeg::PixelFormat::CMYK
    } else {
        turbojpeg::PixelFormat::RGB
    };
    let bpp = format.size();
    let mut pixels = vec![0u8; w * h * bpp];
    let out = turbojpeg::Image {
        pixels: pixels.as_mut_slice(),
        width: w,
        pitch: w * bpp,
        height: h,
        format,
    };
    // TurboJPEG returns an error for warnings too (e.g. "Corrupt JPEG data"), which we keep:
    // the pixels of a damaged scan are not worth reconstructing from.
    dec.decompress(bytes, out)
        .map_err(|e| tj_err("cannot decode JPEG image (damaged?)", e))?;
    let rgb = if cmyk { cmyk_to_rgb_pillow(&pixels) } else { pixels };
    let img = RgbImage::from_raw(w as u32, h as u32, rgb)
        .ok_or_else(|| Error::input(name, "decoded JPEG buffer has the wrong size"))?;
    let orientation = meta
        .exif
        .as_deref()
        .and_then(exif_orientation)
        .or_else(|| meta.xmp.as_deref().and_then(xmp_orientation));
    Ok(orient(img, orientation))
}

/// Pillow's CMYK JPEG path: rawmode `CMYK;I` inverts libjpeg's samples (Adobe polarity), then
/// `convert('RGB')` runs `cmyk2rgb`: `out = CLIP8(nk − MULDIV255(c, nk))` with `nk = 255 − k`.
fn cmyk_to_rgb_pillow(cmyk: &[u8]) -> Vec<u8> {
    fn muldiv255(a: u32, b: u32) -> u32 {
        let t = a * b + 128;
        ((t >> 8) + t) >> 8
    }
    let mut out = Vec::with_capacity(cmyk.len() / 4 * 3);
    for p in cmyk.chunks_exact(4) {
        // Inverted k is 255 − p[3], so Pillow's nk = 255 − (255 − p[3]) is the stored sample.
        let nk = p[3] as u32;
        for &s in &p[..3] {
            let c = 255 - s as u32;
            out.push(nk.saturating_sub(muldiv255(c, nk)) as u8);
        }
    }
    out
}

struct JpegMeta {
    /// An EOI marker follows the last scan.
    complete: bool,
    /// TIFF data of the APP1 `Exif` segments, concatenated as Pillow does.
    exif: Option<Vec<u8>>,
    /// Payload of the last APP1 XMP segment (Pillow keeps the last one).
    xmp: Option<Vec<u8>>,
}

/// Walk the JPEG marker segments from SOI, collecting EXIF/XMP and noting whether an EOI marker
/// is reached. Entropy-coded data after each SOS is skipped (`FF 00` is a stuffed byte, `FF D0..D7`
/// restart markers); thumbnails inside APP segments are skipped with their segment, so their EOI
/// does not count.
fn jpeg_metadata(b: &[u8]) -> JpegMeta {
    let mut meta = JpegMeta {
        complete: false,
        exif: None,
        xmp: None,
    };
    if b.len() < 4 || b[0] != 0xFF || b[1] != 0xD8 {
        return meta;
    }
    let mut i = 2;
    loop {
        if i >= b.len() || b[i] != 0xFF {
            return meta;
        }
        while i < b.len() && b[i] == 0xFF {
            i += 1;
        }
        let Some(&m) = b.get(i) else { return meta };
        i += 1;
        match m {
            0xD9 => {
                meta.complete = true;
                return meta;
            }
            0x01 | 0xD0..=0xD7 => continue,
            _ => {}
        }
        let (Some(&hi), Some(&lo)) = (b.get(i), b.get(i + 1)) else {
            return meta;
        };
        let len = u16::from_be_bytes([hi, lo]) as usize;
        if len < 2 {
            return meta;
        }
        if m == 0xE1 {
            let seg = &b[(i + 2).min(b.len())..(i + len).min(b.len())];
            if let Some(tiff) = seg.strip_prefix(b"Exif\0\0") {
                // Pillow appends later Exif segments to the first one's data.
                meta.exif.get_or_insert_with(Vec::new).extend_from_slice(tiff);
            } else if let Some(x) = seg.strip_prefix(b"http://ns.adobe.com/xap/1.0/\0") {
                meta.xmp = Some(x.to_vec());
            }
        }
        i += len;
        if m == 0xDA {
            loop {
                if i + 1 >= b.len() {
                    return meta;
                }
                if b[i] == 0xFF && b[i + 1] != 0x00 && !(0xD0..=0xD7).contains(&b[i + 1]) && b[i + 1] != 0xFF {
                    break;
                }
                i += 1;
            }
        }
    }
}

/// Orientation 1–8 from TIFF-structured EXIF data; `None` when absent, invalid or damaged.
fn exif_orientation(tiff: &[u8]) -> Option<Orientation> {
    Orientation::from_exif_chunk(tiff)
}

/// Pillow's XMP fallback: the first match of `tiff:Orientation(="|>)([0-9])`.
fn xmp_orientation(xmp: &[u8]) -> Option<Orientation> {
    const KEY: &[u8] = b"tiff:Orientation";
    let mut from = 0;
    while let Some(pos) = xmp[from..].windows(KEY.len()).position(|w| w == KEY) {
        let rest = &xmp[from + pos + KEY.len()..];
        let digit = match rest {
            [b'=', b'"', d, ..] | [b'>', d, ..] if d.is_ascii_digit() => Some(*d - b'0'),
            _ => None,
        };
        if let Some(d) = digit {
            return Orientation::from_exif(d);
        }
        from += pos + 1;
    }
    None
}

fn orient(img: RgbImage, orientation: Option<Orientation>) -> RgbImage {
    match orientation {
        None | Some(Orientation::NoTransforms) => img,
        Some(o) => {
            let mut d = DynamicImage::ImageRgb8(img);
            d.apply_orientation(o);
            d.into_rgb8()
        }
    }
}

fn decode_png(bytes: &[u8], name: &str) -> Result<RgbImage> {
    let header_err = |e| Error::input(name, format!("cannot read the PNG header (damaged?): {e}"));
    // the header alone first, for a message with the declared size; then the decoder that
    // allocates, under the limits
    let (w, h) = PngDecoder::new(Cursor::new(bytes)).map_err(header_err)?.dimensions();
    check_size(name, w as usize, h as usize)?;
    let mut dec = PngDecoder::with_limits(Cursor::new(bytes), crate::limits::image_limits()).map_err(header_err)?;
    // IHDR is the first chunk (the decoder above checked it): bit depth at 24, colour type at 25.
    let grey16 = bytes.get(24..26) == Some(&[16, 0]);
    // A damaged EXIF block only loses the orientation, as in Pillow.
    let orientation = png_exif(bytes)
        .and_then(exif_orientation)
        .or_else(|| match dec.xmp_metadata() {
            Ok(Some(xmp)) => xmp_orientation(&xmp),
            _ => None,
        });
    let img = DynamicImage::from_decoder(dec)
        .map_err(|e| Error::input(name, format!("cannot decode PNG image (damaged or truncated?): {e}")))?;
    let rgb = png_to_rgb_pillow(img, grey16).map_err(|m| Error::input(name, m))?;
    Ok(orient(rgb, orientation))
}

/// The last eXIf chunk before IEND. Pillow reads chunks after IDAT too when it loads the pixels
/// (and `exif_transpose` loads first), where the `image` crate only reports those before IDAT.
fn png_exif(bytes: &[u8]) -> Option<&[u8]> {
    let mut exif = None;
    let mut i = 8;
    while let Some(head) = bytes.get(i..i + 8) {
        let len = u32::from_be_bytes([head[0], head[1], head[2], head[3]]) as usize;
        // A cut-off chunk ends the walk, as it ends Pillow's (the pixels decide success).
        let Some(data) = bytes.get(i + 8..(i + 8).saturating_add(len)) else {
            break;
        };
        match &head[4..8] {
            b"IEND" => break,
            b"eXIf" => exif = Some(data),
            _ => {}
        }
        i = i.saturating_add(12 + len);
    }
    exif
}

/// Pillow's `convert('RGB')` for what the PNG decoder gives (palette and sub-byte depths are
/// already expanded to 8 bits, which matches Pillow's `P` lookup and `L;2`/`L;4` scaling).
fn png_to_rgb_pillow(img: DynamicImage, grey16: bool) -> std::result::Result<RgbImage, String> {
    let (w, h) = (img.width(), img.height());
    let rgb: Vec<u8> = match img {
        DynamicImage::ImageRgb8(i) => return Ok(i),
        DynamicImage::ImageRgba8(i) => i.pixels().flat_map(|p| [p[0], p[1], p[2]]).collect(),
        DynamicImage::ImageLuma8(i) => i.pixels().flat_map(|p| [p[0]; 3]).collect(),
        DynamicImage::ImageLumaA8(i) => i.pixels().flat_map(|p| [p[0]; 3]).collect(),
        // Pillow opens 16-bit grey as `I;16` (tRNS or not) and clips to 255 converting to RGB.
        DynamicImage::ImageLuma16(i) if grey16 => i.pixels().flat_map(|p| [p[0].min(255) as u8; 3]).collect(),
        DynamicImage::ImageLumaA16(i) if grey16 => i.pixels().flat_map(|p| [p[0].min(255) as u8; 3]).collect(),
        // 16-bit grey+alpha, RGB and RGBA open with `;16B` rawmodes, which keep the high byte.
        DynamicImage::ImageLumaA16(i) => i.pixels().flat_map(|p| [(p[0] >> 8) as u8; 3]).collect(),
        DynamicImage::ImageRgb16(i) => i
            .pixels()
            .flat_map(|p| [p[0], p[1], p[2]].map(|v| (v >> 8) as u8))
            .collect(),
        DynamicImage::ImageRgba16(i) => i
            .pixels()
            .flat_map(|p| [p[0], p[1], p[2]].map(|v| (v >> 8) as u8))
            .collect(),
        other => return Err(format!("unexpected PNG pixel layout {:?}", other.color())),
    };
    RgbImage::from_raw(w, h, rgb).ok_or_else(|| "decoded PNG buffer has the wrong size".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xmp_orientation_follows_pillows_pattern() {
        assert_eq!(
            xmp_orientation(b"a tiff:Orientation=\"6\" b"),
            Some(Orientation::Rotate90)
        );
        assert_eq!(
            xmp_orientation(b"<tiff:Orientation>3</tiff:Orientation>"),
            Some(Orientation::Rotate180)
        );
        assert_eq!(
            xmp_orientation(b"tiff:Orientation x tiff:Orientation=\"8\""),
            Some(Orientation::Rotate270)
        );
        assert_eq!(xmp_orientation(b"tiff:Orientation=\"9\""), None);
        assert_eq!(xmp_orientation(b"nothing"), None);
    }

    #[test]
    fn cmyk_formula_matches_pillow_corners() {
        // Stored (Adobe-inverted) samples: 255 is no ink, so all-255 is white.
        assert_eq!(cmyk_to_rgb_pillow(&[255, 255, 255, 255]), vec![255, 255, 255]);
        assert_eq!(cmyk_to_rgb_pillow(&[0, 0, 0, 255]), vec![0, 0, 0]);
        assert_eq!(cmyk_to_rgb_pillow(&[255, 255, 255, 0]), vec![0, 0, 0]);
    }
}
