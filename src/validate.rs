//! Checks of flags and input files that every job runs before it opens the device or writes
//! anything: option ranges (depth scale, RANSAC, refinement, stride, frame counts), the focals
//! file, image headers and model paths. Each failure is an error naming the flag or file (and the
//! frame) at fault; nothing falls back silently.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::{Error, Result};
use huprior3r_geometry::prior::RansacParams;
use huprior3r_geometry::refine_geom::RefineParams;

fn flag(name: &str, msg: impl Into<String>) -> Error {
    Error::input(name, msg)
}

/// A frame size `WxH` (or `WXH`) given to `name`: two integers > 0.
pub fn size_wxh(name: &str, s: &str) -> Result<(usize, usize)> {
    s.split_once(['x', 'X'])
        .and_then(|(w, h)| Some((w.trim().parse::<usize>().ok()?, h.trim().parse::<usize>().ok()?)))
        .filter(|&(w, h)| w > 0 && h > 0)
        .ok_or_else(|| flag(name, format!("`{s}`: expected WxH, e.g. 512x288")))
}

/// A finite number > 0 given to `name`.
pub fn positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(flag(name, format!("must be a finite number > 0, got {v}")))
    }
}

/// The depth scale and the RANSAC parameters of the prior options.
pub fn prior_options(depth_scale: Option<f64>, ransac: &RansacParams) -> Result<()> {
    if let Some(s) = depth_scale {
        positive("--depth-scale", s)?;
    }
    if ransac.iters == 0 {
        return Err(flag("--ransac-iters", "must be at least 1"));
    }
    // a threshold over 1 km of depth accepts every sample: surely a unit mistake
    if !(ransac.tau.is_finite() && ransac.tau > 0.0 && ransac.tau <= 1000.0) {
        return Err(flag(
            "--ransac-tau",
            format!(
                "must be a finite threshold in (0, 1000] depth units (metres), got {}",
                ransac.tau
            ),
        ));
    }
    Ok(())
}

/// The refinement's trigger, margin and dilation.
pub fn refine_params(p: &RefineParams) -> Result<()> {
    if !(p.area_frac.is_finite() && p.area_frac > 0.0 && p.area_frac <= 1.0) {
        return Err(flag(
            "--refine-area-frac",
            format!("must be a fraction in (0, 1], got {}", p.area_frac),
        ));
    }
    if !(p.margin.is_finite() && (0.0..=10.0).contains(&p.margin)) {
        return Err(flag(
            "--refine-margin",
            format!("must be a fraction in [0, 10] of the box size, got {}", p.margin),
        ));
    }
    if p.dilate > 256 {
        return Err(flag(
            "--refine-dilate",
            format!("must be at most 256 network pixels, got {}", p.dilate),
        ));
    }
    Ok(())
}

/// A preprocessing size: at least the 16 px patch and at most 4096.
pub fn image_size(size: usize) -> Result<()> {
    if !(16..=4096).contains(&size) {
        return Err(flag(
            "--image-size",
            format!("must be between 16 and 4096 pixels, got {size}"),
        ));
    }
    Ok(())
}

/// A focal given on the command line (`--focal`, `--default-focal`).
pub fn focal(name: &str, f: f64) -> Result<()> {
    if f.is_finite() && f > 0.0 && f < 1e7 {
        Ok(())
    } else {
        Err(flag(
            name,
            format!("focal {f} must be a positive number of pixels (below 1e7)"),
        ))
    }
}

/// A focals file: a JSON object `{ "<frame stem>": focal, … }` whose every value is a finite
/// focal in pixels. Anything else (an array, a string value, a negative focal) is an error naming
/// the file and the frame.
pub fn read_focals(path: &Path) -> Result<BTreeMap<String, f64>> {
    let v = crate::limits::read_json(path, "focals")?;
    parse_focals(&v, &path.display().to_string())
}

/// [`read_focals`] on parsed JSON; `name` names the file in errors.
pub fn parse_focals(v: &serde_json::Value, name: &str) -> Result<BTreeMap<String, f64>> {
    let obj = v.as_object().ok_or_else(|| {
        let kind = match v {
            serde_json::Value::Array(_) => "an array",
            serde_json::Value::String(_) => "a string",
            serde_json::Value::Number(_) => "a number",
            serde_json::Value::Bool(_) => "a boolean",
            serde_json::Value::Null => "null",
            serde_json::Value::Object(_) => "an object",
        };
        Error::input(
            name,
            format!("focals must be a JSON object {{\"<frame stem>\": focal in pixels, …}}, this is {kind}"),
        )
    })?;
    let mut out = BTreeMap::new();
    for (k, val) in obj {
        let f = val.as_f64().ok_or_else(|| {
            Error::input(
                name,
                format!("frame `{k}`: focal must be a number of pixels, got {val}"),
            )
        })?;
        if !(f.is_finite() && f > 0.0 && f < 1e7) {
            return Err(Error::input(
                name,
                format!("frame `{k}`: focal {f} must be a positive number of pixels (below 1e7)"),
            ));
        }
        out.insert(k.clone(), f);
    }
    Ok(out)
}

/// A model path: a folder with `config.json` (under the JSON size cap; its contents, which may
/// hold Python's `Infinity` tokens, are parsed by the model loader) and `model.safetensors`, or a
/// `.safetensors` file. What is inside is checked when it is loaded.
pub fn model_path(path: &Path) -> Result<()> {
    let name = path.display().to_string();
    if path.is_dir() {
        let cfg = path.join("config.json");
        if !cfg.is_file() {
            return Err(Error::input(name, "model folder has no config.json"));
        }
        crate::limits::read_capped(&cfg, crate::limits::MAX_JSON_BYTES, "model config")?;
        if !path.join("model.safetensors").is_file() {
            return Err(Error::input(name, "model folder has no model.safetensors"));
        }
        Ok(())
    } else if path.is_file() {
        Ok(())
    } else {
        Err(Error::input(
            name,
            "no such model: expected a folder (config.json + model.safetensors) or a .safetensors file",
        ))
    }
}

/// An output folder: absent, or a folder.
pub fn out_dir(path: &Path) -> Result<()> {
    if path.exists() && !path.is_dir() {
        return Err(Error::input(
            path.display().to_string(),
            "output path exists and is not a folder",
        ));
    }
    Ok(())
}

/// An input file that must exist and be a file.
pub fn input_file(path: &Path, what: &str) -> Result<()> {
    if path.is_file() {
        Ok(())
    } else if path.is_dir() {
        Err(Error::input(
            path.display().to_string(),
            format!("is a folder, not a file ({what})"),
        ))
    } else {
        Err(Error::input(path.display().to_string(), format!("no such {what} file")))
    }
}
