//! The Rust↔WGSL kernel contract, without a device: every shader module of the engine's family
//! table is reflected with naga and compared with its Rust declarations (params struct fields,
//! offsets and size; bindings with their access; workgroup size; the constants the Rust side
//! sizes dispatches by), and every pipeline variant passes naga validation. A deliberately wrong
//! declaration is rejected with a message naming the kernel and the field.

use huprior3r_engine::kernel::{Binding, EntryPoint, KernelFamily, KernelParams, WgslConst};
use huprior3r_engine::kernel_params;
use huprior3r_engine::ops::{self, matmul};
use huprior3r_engine::shaders::{check_contract, check_modules, validate};

fn engine_modules() -> Vec<&'static KernelFamily> {
    ops::FAMILIES.iter().flat_map(|f| f.shaders.iter().copied()).collect()
}

#[test]
fn every_engine_module_matches_its_rust_declarations() {
    let variants = ops::all_kernels();
    let cov = check_modules(&engine_modules(), &variants).unwrap_or_else(|e| panic!("{}", e.join("\n")));
    println!("contract coverage: {cov:?}, {} variants", variants.len());
    assert!(
        cov.modules >= 11 && cov.entry_points >= 22 && cov.params_structs == cov.entry_points,
        "{cov:?}"
    );
    assert!(cov.bindings >= 100 && cov.constants >= 10, "{cov:?}");
}

#[test]
fn every_family_has_cases_and_every_module_one_row() {
    let mut seen: Vec<&str> = Vec::new();
    for f in ops::FAMILIES {
        assert!(
            !(f.cases)(ops::cases::Mode::Test).is_empty(),
            "family `{}` has no test cases",
            f.name
        );
        assert!(!seen.contains(&f.name), "family `{}` twice", f.name);
        seen.push(f.name);
    }
    let mut names: Vec<&str> = engine_modules().iter().map(|m| m.name).collect();
    let n = names.len();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), n, "a shader module is listed by two families");
}

kernel_params! {
    /// A wrong copy of matmul's params: `k` and `n` swapped, `flags` as f32, no padding.
    pub struct WrongMatmulParams {
        /// Rows.
        pub m: u32,
        /// Swapped with `k`.
        pub n: u32,
        /// Swapped with `n`.
        pub k: u32,
        /// Offset of A.
        pub off_a: u32,
        /// Offset of the residual.
        pub off_r: u32,
        /// Offset of out.
        pub off_o: u32,
        /// Wrong type.
        pub flags: f32,
    }
}

static WRONG: KernelFamily = KernelFamily {
    name: "matmul_wrong",
    source: matmul::MATMUL.source,
    entries: &[EntryPoint {
        name: "matmul_gpu",
        params: WrongMatmulParams::LAYOUT,
        bindings: &[
            Binding::PARAMS,
            Binding::read(1),
            Binding::read(2),
            Binding::read(3),
            Binding::read(4),
            Binding::read(5),
            Binding::read(6),
            Binding::read(7),
            Binding::read(9),
        ],
        workgroup_size: [8, 8, 1],
    }],
    constants: &[
        WgslConst { name: "TM", value: 32 },
        WgslConst {
            name: "NO_SUCH",
            value: 1,
        },
    ],
};

#[test]
fn a_wrong_declaration_is_rejected_naming_kernel_and_field() {
    let errs = check_contract(&WRONG).expect_err("a wrong declaration passed");
    let all = errs.join("\n");
    println!("{all}");
    let has = |needles: &[&str]| errs.iter().any(|e| needles.iter().all(|n| e.contains(n)));
    assert!(has(&["matmul_wrong.matmul_gpu", "field #1", "`k`", "`n`"]), "{all}");
    assert!(has(&["matmul_wrong.matmul_gpu", "`flags`", "u32", "f32"]), "{all}");
    assert!(has(&["matmul_wrong.matmul_gpu", "size is 32", "28"]), "{all}");
    assert!(
        has(&["matmul_wrong.matmul_gpu", "binding 5", "`out`", "ReadWrite", "Read"]),
        "{all}"
    );
    assert!(has(&["matmul_wrong.matmul_gpu", "binding 9", "not use"]), "{all}");
    assert!(
        has(&["matmul_wrong.matmul_gpu", "workgroup size", "[16, 16, 1]"]),
        "{all}"
    );
    assert!(has(&["matmul_wrong", "`TM`", "64", "32"]), "{all}");
    assert!(has(&["matmul_wrong", "`NO_SUCH`"]), "{all}");
}

#[test]
fn a_broken_override_or_entry_is_reported() {
    use huprior3r_engine::kernel::Kernel;
    let k = Kernel::new(&matmul::MATMUL_LAVAPIPE, "matmul_lavapipe").with("NO_SUCH_CONSTANT", 1);
    let e = validate(&k).unwrap_err().to_string();
    assert!(e.contains("NO_SUCH_CONSTANT"), "{e}");
    let k = Kernel::new(&matmul::MATMUL, "no_such_entry");
    assert!(validate(&k).unwrap_err().to_string().contains("no_such_entry"));
    let errs = check_modules(&[&matmul::MATMUL], &[k]).unwrap_err().join("\n");
    assert!(
        errs.contains("matmul.no_such_entry") && errs.contains("matmul.matmul_gpu"),
        "{errs}"
    );
}

/// The modules no op launches (the roofline micro-kernels) under the same checks.
#[test]
fn every_non_op_module_matches_its_rust_declarations() {
    use huprior3r_engine::{roofline, shaders::NON_OP_MODULES};
    let cov = check_modules(NON_OP_MODULES, &roofline::all_kernels()).unwrap_or_else(|e| panic!("{}", e.join("\n")));
    println!("non-op contract coverage: {cov:?}");
    assert_eq!(
        (cov.modules, cov.entry_points, cov.params_structs),
        (1, 5, 5),
        "{cov:?}"
    );
    assert_eq!((cov.params_fields, cov.bindings, cov.constants), (40, 12, 1), "{cov:?}");
}
