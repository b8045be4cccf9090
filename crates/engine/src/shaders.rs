//! The WGSL side of the kernel contract, checked without a device: naga validation of every
//! pipeline variant, and reflection of every shader module against its Rust declarations.
//!
//! Variants are expressed with WGSL `override` constants, never by editing shader text, so each
//! file stays plain WGSL that naga (and any editor) can read. [`validate`] checks one variant the
//! way a driver would see it: parse, validate, substitute the overrides, validate again, and emit
//! SPIR-V. [`check_contract`] parses a [`KernelFamily`]'s module and compares each declared
//! [`EntryPoint`](crate::kernel::EntryPoint) with what naga reflects: the params struct's fields
//! (names, offsets, scalar types) and size, the bindings the entry point uses (index, uniform /
//! storage read / read_write), the workgroup size, and the declared module constants. Unit tests
//! run both over the engine's families; the model crate runs them over its own.

use std::collections::BTreeMap;

use crate::error::{Error, Result};
use crate::kernel::{Access, Kernel, KernelFamily, Scalar};

/// The complete source of a shader module: the named files of `shaders/` (without `.wgsl`)
/// concatenated in order, since WGSL has no includes. Preludes come first: `common` (erf, GELU,
/// expm1, grid helpers) always, `weights` (the f32/f16 weight bindings and loaders) for the
/// modules with weights, and a base file where a module builds on another (e.g.
/// `matmul_lavapipe` = the subgroup kernel on top of `matmul`'s bindings). Paths are resolved
/// from the calling crate's manifest, two levels below the repository root.
#[macro_export]
macro_rules! wgsl_source {
    ($first:literal $(, $file:literal)* $(,)?) => {
        concat!(
            include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shaders/", $first, ".wgsl"))
            $(, "\n", include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shaders/", $file, ".wgsl")))*
        )
    };
}

/// Validates one variant without a device (see the module docs).
pub fn validate(kernel: &Kernel) -> Result<()> {
    let err = |msg: String| Error::Shader {
        shader: kernel.label(),
        msg,
    };
    let src = kernel.source();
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

/// What the contract check covered (for reports and a lower bound in tests).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Coverage {
    /// Shader modules reflected.
    pub modules: usize,
    /// Entry points compared.
    pub entry_points: usize,
    /// Params structs compared (one per entry point).
    pub params_structs: usize,
    /// Params fields compared.
    pub params_fields: usize,
    /// Bindings compared.
    pub bindings: usize,
    /// Module constants compared.
    pub constants: usize,
}

impl std::ops::AddAssign for Coverage {
    fn add_assign(&mut self, o: Coverage) {
        self.modules += o.modules;
        self.entry_points += o.entry_points;
        self.params_structs += o.params_structs;
        self.params_fields += o.params_fields;
        self.bindings += o.bindings;
        self.constants += o.constants;
    }
}

fn scalar_name(s: Scalar) -> &'static str {
    match s {
        Scalar::U32 => "u32",
        Scalar::I32 => "i32",
        Scalar::F32 => "f32",
    }
}

fn wgsl_scalar(module: &naga::Module, ty: naga::Handle<naga::Type>) -> Option<Scalar> {
    match module.types[ty].inner {
        naga::TypeInner::Scalar(naga::Scalar { kind, width: 4 }) => match kind {
            naga::ScalarKind::Uint => Some(Scalar::U32),
            naga::ScalarKind::Sint => Some(Scalar::I32),
            naga::ScalarKind::Float => Some(Scalar::F32),
            _ => None,
        },
        _ => None,
    }
}

fn literal_u32(module: &naga::Module, e: naga::Handle<naga::Expression>) -> Option<u32> {
    match module.global_expressions[e] {
        naga::Expression::Literal(naga::Literal::U32(v)) => Some(v),
        naga::Expression::Literal(naga::Literal::I32(v)) => u32::try_from(v).ok(),
        naga::Expression::Literal(naga::Literal::AbstractInt(v)) => u32::try_from(v).ok(),
        _ => None,
    }
}

/// Reflects `family`'s WGSL with naga and compares it with the Rust declarations; returns one
/// message per disagreement, each naming the module, entry point and field or binding.
pub fn check_contract(family: &KernelFamily) -> std::result::Result<Coverage, Vec<String>> {
    let name = family.name;
    let src = family.source;
    let module = naga::front::wgsl::parse_str(src).map_err(|e| vec![format!("{name}: {}", e.emit_to_string(src))])?;
    let mut validator =
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all());
    let info = validator
        .validate(&module)
        .map_err(|e| vec![format!("{name}: {}", e.emit_to_string(src))])?;
    let mut errs = Vec::new();
    let mut cov = Coverage {
        modules: 1,
        ..Coverage::default()
    };
    for ep in family.entries {
        let at = format!("{name}.{}", ep.name);
        let Some(i) = module.entry_points.iter().position(|e| e.name == ep.name) else {
            errs.push(format!("{at}: no such entry point in the WGSL"));
            continue;
        };
        cov.entry_points += 1;
        let wep = &module.entry_points[i];
        if wep.workgroup_size != ep.workgroup_size || wep.workgroup_size_overrides.is_some() {
            errs.push(format!(
                "{at}: workgroup size is {:?} in the WGSL, {:?} on the Rust side",
                wep.workgroup_size, ep.workgroup_size
            ));
        }
        // The bindings this entry point uses, as naga's analysis sees them (callees included).
        let fi = info.get_entry_point(i);
        let mut used = BTreeMap::new();
        for (h, gv) in module.global_variables.iter() {
            let Some(rb) = &gv.binding else { continue };
            if fi[h].is_empty() {
                continue;
            }
            let access = match gv.space {
                naga::AddressSpace::Uniform => Access::Uniform,
                naga::AddressSpace::Storage { access } if access.contains(naga::StorageAccess::STORE) => {
                    Access::ReadWrite
                }
                naga::AddressSpace::Storage { .. } => Access::Read,
                naga::AddressSpace::Handle
                    if matches!(
                        module.types[gv.ty].inner,
                        naga::TypeInner::Image {
                            dim: naga::ImageDimension::D2,
                            arrayed: false,
                            class: naga::ImageClass::Sampled {
                                kind: naga::ScalarKind::Float,
                                multi: false
                            },
                        }
                    ) =>
                {
                    Access::Texture
                }
                _ => continue,
            };
            if rb.group != 0 {
                errs.push(format!(
                    "{at}: `{}` is in group {}, the engine binds group 0 only",
                    gv.name.as_deref().unwrap_or("?"),
                    rb.group
                ));
            }
            used.insert(rb.binding, (access, gv.name.clone().unwrap_or_default(), h));
        }
        let mut declared = BTreeMap::new();
        for b in ep.bindings {
            if declared.insert(b.index, b.access).is_some() {
                errs.push(format!("{at}: binding {} declared twice", b.index));
            }
        }
        for (&idx, &(access, ref var, _)) in &used {
            match declared.get(&idx) {
                None => errs.push(format!(
                    "{at}: binding {idx} (`{var}`, {access:?}) is used by the WGSL but not declared"
                )),
                Some(&d) if d != access => errs.push(format!(
                    "{at}: binding {idx} (`{var}`) is {access:?} in the WGSL, declared {d:?}"
                )),
                Some(_) => cov.bindings += 1,
            }
        }
        for &idx in declared.keys() {
            if !used.contains_key(&idx) {
                errs.push(format!(
                    "{at}: binding {idx} is declared but the WGSL entry point does not use it"
                ));
            }
        }
        // The params struct: the uniform at binding 0.
        let p = &ep.params;
        let Some(&(Access::Uniform, ref var, h)) = used.get(&0) else {
            errs.push(format!("{at}: no uniform params at binding 0 in the WGSL"));
            continue;
        };
        let ty = module.global_variables[h].ty;
        let naga::TypeInner::Struct { ref members, span } = module.types[ty].inner else {
            errs.push(format!("{at}: params `{var}` is not a struct"));
            continue;
        };
        cov.params_structs += 1;
        let wname = module.types[ty].name.clone().unwrap_or_default();
        let pre = format!("{at}: params {} (WGSL `{wname}`)", p.name);
        if span as usize != p.size {
            errs.push(format!("{pre}: size is {span} bytes in the WGSL, {} in Rust", p.size));
        }
        for (k, m) in members.iter().enumerate() {
            let mname = m.name.as_deref().unwrap_or("?");
            let Some(f) = p.fields.get(k) else {
                errs.push(format!("{pre}: WGSL field `{mname}` (#{k}) has no Rust field"));
                continue;
            };
            cov.params_fields += 1;
            if f.name != mname {
                errs.push(format!(
                    "{pre}: field #{k} is `{mname}` in the WGSL, `{}` in Rust",
                    f.name
                ));
            }
            if f.offset != m.offset as usize {
                errs.push(format!(
                    "{pre}: field `{}` is at offset {} in the WGSL, {} in Rust",
                    f.name, m.offset, f.offset
                ));
            }
            match wgsl_scalar(&module, m.ty) {
                Some(s) if s == f.ty => {}
                s => errs.push(format!(
                    "{pre}: field `{}` is {} in the WGSL, {} in Rust",
                    f.name,
                    s.map_or("not a 4-byte scalar", scalar_name),
                    scalar_name(f.ty)
                )),
            }
        }
        for f in p.fields.iter().skip(members.len()) {
            errs.push(format!("{pre}: Rust field `{}` has no WGSL field", f.name));
        }
    }
    for c in family.constants {
        let wgsl = module
            .constants
            .iter()
            .find(|(_, k)| k.name.as_deref() == Some(c.name))
            .map(|(_, k)| literal_u32(&module, k.init))
            .or_else(|| {
                module
                    .overrides
                    .iter()
                    .find(|(_, o)| o.name.as_deref() == Some(c.name))
                    .map(|(_, o)| o.init.and_then(|e| literal_u32(&module, e)))
            });
        match wgsl {
            None => errs.push(format!("{name}: constant `{}` is not in the WGSL", c.name)),
            Some(None) => errs.push(format!(
                "{name}: constant `{}` is not an integer literal in the WGSL",
                c.name
            )),
            Some(Some(v)) if v != c.value => errs.push(format!(
                "{name}: constant `{}` is {v} in the WGSL, {} on the Rust side",
                c.name, c.value
            )),
            Some(Some(_)) => cov.constants += 1,
        }
    }
    if errs.is_empty() {
        Ok(cov)
    } else {
        Err(errs)
    }
}

/// The device-free checks of a family table: every shader module's contract, every variant
/// declared by its module and valid under naga, every declared entry point selected by some
/// variant. Returns the coverage, or one message per failure.
pub fn check_modules(
    modules: &[&'static KernelFamily],
    variants: &[Kernel],
) -> std::result::Result<Coverage, Vec<String>> {
    let mut cov = Coverage::default();
    let mut errs = Vec::new();
    for m in modules {
        match check_contract(m) {
            Ok(c) => cov += c,
            Err(e) => errs.extend(e),
        }
        for ep in m.entries {
            if !variants
                .iter()
                .any(|k| std::ptr::eq(k.family, *m) && k.entry == ep.name)
            {
                errs.push(format!("{}.{}: declared but no variant selects it", m.name, ep.name));
            }
        }
    }
    for k in variants {
        if !modules.iter().any(|m| std::ptr::eq(k.family, *m)) {
            errs.push(format!("{}: its module is not in the table", k.label()));
        }
        if k.family.entry(k.entry).is_none() {
            errs.push(format!("{}: entry point not declared by its module", k.label()));
        }
        if let Err(e) = validate(k) {
            errs.push(e.to_string());
        }
    }
    if errs.is_empty() {
        Ok(cov)
    } else {
        Err(errs)
    }
}

/// Shader modules that no op launches (the roofline micro-kernels): outside the family tables,
/// validated by the contract test and counted as included by [`unused_shader_files`].
pub static NON_OP_MODULES: &[&KernelFamily] = &[&crate::roofline::ROOFLINE];

/// The `.wgsl` files of `shaders/` that no module of `modules` (nor of [`NON_OP_MODULES`])
/// includes (an unincluded file would go untested). A module includes a file when the file's
/// text is part of its source.
pub fn unused_shader_files(modules: &[&'static KernelFamily]) -> Vec<String> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders");
    let mut out = Vec::new();
    for e in std::fs::read_dir(&dir).expect("shaders/") {
        let name = e.expect("shaders/ entry").file_name().into_string().unwrap_or_default();
        if name.ends_with(".wgsl") {
            let text = std::fs::read_to_string(dir.join(&name)).unwrap_or_default();
            if !modules
                .iter()
                .chain(NON_OP_MODULES)
                .any(|m| m.source.contains(text.as_str()))
            {
                out.push(name);
            }
        }
    }
    out.sort();
    out
}
