//! Python values ↔ the engine's inputs and outputs: images and depth maps arrive as numpy arrays
//! or file paths and are checked here (each refusal names the argument); result tensors leave as
//! numpy arrays that own the engine's buffers, so the GPU readback is the only copy.

use std::path::PathBuf;

use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{IntoPyArray, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use huprior3r::{Error, HostTensor};

/// An image argument: a file to decode, or RGB8 pixels already in memory.
pub enum ImageArg {
    /// A PNG or JPEG file.
    Path(PathBuf),
    /// `H×W×3` uint8 pixels.
    Pixels(image::RgbImage),
}

/// A depth-map argument: a file (`.npy`, or a grayscale PNG with a depth scale) or `[H, W]` values.
pub enum DepthArg {
    /// A depth file, read by the engine's own loader.
    Path(PathBuf),
    /// The values (f32, the depth scale already applied) and the argument's name.
    Map(HostTensor),
}

/// An [`Error::Input`] about the argument `name`.
pub fn input(name: &str, msg: impl Into<String>) -> Error {
    Error::Input {
        name: name.to_string(),
        msg: msg.into(),
    }
}

/// `str` and `os.PathLike` are paths; anything else is not.
fn as_path(obj: &Bound<'_, PyAny>) -> PyResult<Option<PathBuf>> {
    if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__")? {
        return Ok(Some(obj.extract::<PathBuf>()?));
    }
    Ok(None)
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

fn describe(a: &Bound<'_, PyUntypedArray>) -> String {
    let dims: Vec<String> = a.shape().iter().map(|d| d.to_string()).collect();
    let tuple = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    format!("dtype {} and shape {tuple}", a.dtype())
}

/// An image argument called `name`: a path, or a C- or otherwise-ordered `H×W×3` uint8 array.
pub fn image_arg(obj: &Bound<'_, PyAny>, name: &str) -> Result<ImageArg, Error> {
    if let Some(p) = as_path(obj).map_err(|e| input(name, e.to_string()))? {
        return Ok(ImageArg::Path(p));
    }
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        return Err(input(
            name,
            format!(
                "expected an H×W×3 uint8 numpy array or an image file path, got {}",
                type_name(obj)
            ),
        ));
    };
    let shape = arr.shape();
    let is_u8 = arr.dtype().is_equiv_to(&numpy::dtype::<u8>(obj.py()));
    if !is_u8 || shape.len() != 3 || shape[2] != 3 {
        return Err(input(
            name,
            format!("expected an H×W×3 uint8 RGB array, got {}", describe(arr)),
        ));
    }
    let (h, w) = (shape[0], shape[1]);
    let limit = huprior3r::decode::MAX_PIXELS;
    if h == 0 || w == 0 || h.saturating_mul(w) > limit || h > u32::MAX as usize || w > u32::MAX as usize {
        return Err(input(
            name,
            format!("image is {w}×{h} (W×H): it must be non-empty and at most {limit} pixels"),
        ));
    }
    let typed = arr
        .cast::<PyArrayDyn<u8>>()
        .map_err(|e| input(name, e.to_string()))?
        .readonly();
    let view = typed.as_array();
    // A C-contiguous array is taken as it is; any other layout is read in row-major order.
    let bytes = match view.as_slice() {
        Some(s) => s.to_vec(),
        None => view.iter().copied().collect(),
    };
    let img = image::RgbImage::from_raw(w as u32, h as u32, bytes)
        .ok_or_else(|| input(name, "pixel buffer does not match its shape"))?;
    Ok(ImageArg::Pixels(img))
}

/// A depth-map argument called `name`: a path, or a real-valued `[H, W]` (or `[H, W, 1]`) array,
/// converted to f32 and multiplied by `depth_scale` as the engine does for `.npy` files.
pub fn depth_arg(obj: &Bound<'_, PyAny>, name: &str, depth_scale: Option<f64>) -> Result<DepthArg, Error> {
    if let Some(p) = as_path(obj).map_err(|e| input(name, e.to_string()))? {
        return Ok(DepthArg::Path(p));
    }
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        return Err(input(
            name,
            format!(
                "expected an H×W numpy array or a depth file path (.npy or 16-bit PNG), got {}",
                type_name(obj)
            ),
        ));
    };
    let shape = arr.shape().to_vec();
    let kind = arr.dtype().kind();
    let (h, w) = match shape.as_slice() {
        [h, w] | [h, w, 1] if matches!(kind, b'f' | b'i' | b'u') => (*h, *w),
        _ => {
            return Err(input(
                name,
                format!(
                    "expected a real-valued H×W depth array (float or integer), got {}",
                    describe(arr)
                ),
            ))
        }
    };
    // numpy's own cast to float32 (round to nearest), the conversion the .npy reader makes.
    let f32s = obj
        .call_method1("astype", ("float32",))
        .map_err(|e| input(name, e.to_string()))?;
    let typed = f32s
        .cast::<PyArrayDyn<f32>>()
        .map_err(|e| input(name, e.to_string()))?
        .readonly();
    let view = typed.as_array();
    let mut data: Vec<f32> = match view.as_slice() {
        Some(s) => s.to_vec(),
        None => view.iter().copied().collect(),
    };
    if let Some(s) = depth_scale.filter(|&s| s != 1.0) {
        for v in &mut data {
            *v = (f64::from(*v) * s) as f32;
        }
    }
    Ok(DepthArg::Map(HostTensor::new(&[h, w], data)?))
}

/// A tensor as a numpy array of its shape that takes over its buffer (no copy).
pub fn tensor_to_numpy<'py>(py: Python<'py>, t: HostTensor) -> PyResult<Bound<'py, PyAny>> {
    let a = ArrayD::from_shape_vec(IxDyn(&t.shape), t.data)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(format!("tensor shape: {e}")))?;
    Ok(a.into_pyarray(py).into_any())
}

/// Named tensors as a dict of numpy arrays, in order.
pub fn tensors_to_dict<'py>(py: Python<'py>, tensors: Vec<(String, HostTensor)>) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, t) in tensors {
        d.set_item(name, tensor_to_numpy(py, t)?)?;
    }
    Ok(d)
}

/// Row-major matrices stacked as one `[N, R, C]` float64 array.
pub fn matrices_to_numpy<'py, const R: usize, const C: usize>(
    py: Python<'py>,
    ms: &[[[f64; C]; R]],
) -> PyResult<Bound<'py, PyAny>> {
    let data: Vec<f64> = ms.iter().flat_map(|m| m.iter().flatten().copied()).collect();
    let a = ArrayD::from_shape_vec(IxDyn(&[ms.len(), R, C]), data)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(format!("matrix shape: {e}")))?;
    Ok(a.into_pyarray(py).into_any())
}
