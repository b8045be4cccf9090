//! The WGSL kernel library: every shader file of `shaders/`, and the pipeline variants
//! (file, entry point, override constants) that the ops select from.
//!
//! Variants are expressed with WGSL `override` constants, never by editing shader text, so each
//! file stays plain WGSL that naga (and any editor) can read. [`validate`] checks one variant the
//! way a driver would see it: parse, validate, substitute the overrides, validate again, and emit
//! SPIR-V. It needs no device; a unit test runs it over [`crate::ops::all_kernels`].

use crate::error::{Error, Result};

/// One `.wgsl` file of `shaders/`, with its preludes prepended, since WGSL has no includes:
/// `shaders/common.wgsl` (erf, GELU, expm1, grid helpers) always, and `shaders/weights.wgsl`
/// (the f32/f16 weight bindings and loaders) for the files with weights; a `with_base` file also
/// gets its base file (e.g. `matmul_cpu` = the subgroup kernel on top of `matmul`'s bindings).
pub struct ShaderFile {
    pub name: &'static str,
    pub source: &'static str,
}

macro_rules! shader_files {
    (plain: [$($name:literal),* $(,)?], with_weights: [$($wname:literal),* $(,)?],
     with_base: [$(($xname:literal, $xbase:literal)),* $(,)?] $(,)?) => {
        pub const FILES: &[ShaderFile] = &[
            $(ShaderFile {
                name: $name,
                source: concat!(
                    include_str!("../../../shaders/common.wgsl"),
                    "\n",
                    include_str!(concat!("../../../shaders/", $name, ".wgsl"))
                ),
            },)*
            $(ShaderFile {
                name: $wname,
                source: concat!(
                    include_str!("../../../shaders/common.wgsl"),
                    "\n",
                    include_str!("../../../shaders/weights.wgsl"),
                    "\n",
                    include_str!(concat!("../../../shaders/", $wname, ".wgsl"))
                ),
            },)*
            $(ShaderFile {
                name: $xname,
                source: concat!(
                    include_str!("../../../shaders/common.wgsl"),
                    "\n",
                    include_str!("../../../shaders/weights.wgsl"),
                    "\n",
                    include_str!(concat!("../../../shaders/", $xbase, ".wgsl")),
                    "\n",
                    include_str!(concat!("../../../shaders/", $xname, ".wgsl"))
                ),
            },)*
        ];
    };
}

shader_files! {
    plain: ["elementwise", "layer_norm", "softmax", "resize", "layout", "attention", "rope"],
    with_weights: ["matmul", "conv2d", "conv_transpose2d"],
    with_base: [("matmul_cpu", "matmul")],
}

/// A compute pipeline variant: one entry point of one file with its override constants.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Kernel {
    pub file: &'static str,
    pub entry: &'static str,
    /// Override constants (bools as 0/1).
    pub constants: Vec<(&'static str, u32)>,
}

impl Kernel {
    pub fn new(file: &'static str, entry: &'static str) -> Kernel {
        Kernel {
            file,
            entry,
            constants: Vec::new(),
        }
    }
    pub fn with(mut self, name: &'static str, value: u32) -> Kernel {
        self.constants.push((name, value));
        self
    }
    pub fn source(&self) -> Result<&'static str> {
        source(self.file)
    }
    /// A short label, e.g. `matmul.matmul_cpu[W_F16=1]`.
    pub fn label(&self) -> String {
        let mut s = format!("{}.{}", self.file, self.entry);
        if !self.constants.is_empty() {
            let c: Vec<String> = self.constants.iter().map(|(k, v)| format!("{k}={v}")).collect();
            s.push_str(&format!("[{}]", c.join(",")));
        }
        s
    }
}

pub fn source(file: &str) -> Result<&'static str> {
    FILES
        .iter()
        .find(|f| f.name == file)
        .map(|f| f.source)
        .ok_or_else(|| Error::Shader {
            shader: file.to_string(),
            msg: "no such shader file".into(),
        })
}

/// Validates one variant without a device (see the module docs).
pub fn validate(kernel: &Kernel) -> Result<()> {
    let err = |msg: String| Error::Shader {
        shader: kernel.label(),
        msg,
    };
    let src = kernel.source()?;
    let module = naga::front::wgsl::parse_str(src).map_err(|e| err(e.emit_to_string(src)))?;
    let mut validator =
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all());
    let info = validator.validate(&module).map_err(|e| err(e.emit_to_string(src)))?;
    if !module.entry_points.iter().any(|ep| ep.name == kernel.entry) {
        return Err(err(format!("no entry point `{}`", kernel.entry)));
    }
    let mut constants = naga::back::PipelineConstants::default();
    for (k, v) in &kernel.constants {
        if !module.overrides.iter().any(|(_, o)| o.name.as_deref() == Some(*k)) {
            return Err(err(format!("no override constant `{k}`")));
        }
        constants.insert(k.to_string(), *v as f64);
    }
    let (module2, info2) = naga::back::pipeline_constants::process_overrides(
        &module,
        &info,
        Some((naga::ShaderStage::Compute, kernel.entry)),
        &constants,
    )
    .map_err(|e| err(format!("override substitution: {e}")))?;
    let opts = naga::back::spv::Options::default();
    let pipe = naga::back::spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: kernel.entry.to_string(),
    };
    naga::back::spv::write_vec(&module2, &info2, &opts, Some(&pipe)).map_err(|e| err(format!("SPIR-V: {e}")))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every variant the ops can select passes naga (parse, validate, overrides, SPIR-V).
    #[test]
    fn every_kernel_variant_validates() {
        let kernels = crate::ops::all_kernels();
        assert!(kernels.len() >= 10, "too few kernels registered: {}", kernels.len());
        let mut failures = Vec::new();
        for k in &kernels {
            if let Err(e) = validate(k) {
                failures.push(e.to_string());
            }
        }
        assert!(failures.is_empty(), "{}", failures.join("\n"));
    }

    /// Every shader file is used by at least one registered variant, and every file parses alone.
    #[test]
    fn every_file_is_used_and_parses() {
        let kernels = crate::ops::all_kernels();
        for f in FILES {
            assert!(
                kernels.iter().any(|k| k.file == f.name),
                "shader file `{}` has no registered variant",
                f.name
            );
            naga::front::wgsl::parse_str(f.source)
                .unwrap_or_else(|e| panic!("{}: {}", f.name, e.emit_to_string(f.source)));
        }
    }

    /// Every `.wgsl` file in `shaders/` is registered (an unregistered file would go untested).
    #[test]
    fn every_shader_file_on_disk_is_registered() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders");
        for e in std::fs::read_dir(&dir).unwrap() {
            let name = e.unwrap().file_name().into_string().unwrap();
            if let Some(stem) = name.strip_suffix(".wgsl") {
                if stem != "common" && stem != "weights" {
                    assert!(
                        FILES.iter().any(|f| f.name == stem),
                        "shaders/{name} is not in shader_files!"
                    );
                }
            }
        }
    }

    #[test]
    fn a_broken_override_is_reported() {
        let k = Kernel::new("matmul_cpu", "matmul_cpu").with("NO_SUCH_CONSTANT", 1);
        let e = validate(&k).unwrap_err().to_string();
        assert!(e.contains("NO_SUCH_CONSTANT"), "{e}");
        let k = Kernel::new("matmul", "no_such_entry");
        assert!(validate(&k).unwrap_err().to_string().contains("no_such_entry"));
    }
}
