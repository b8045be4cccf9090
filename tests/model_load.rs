//! Model loading: the accepted layouts (folder, single file), and one clear error for each bad
//! checkpoint (truncated, missing or mis-shaped tensor, another architecture, bad config).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

mod common;
use common::test_device;

use huprior3r_core::Rng;
use huprior3r_model::{LoadOptions, Network};
use safetensors::tensor::TensorView;
use safetensors::SafeTensors;

fn fixture() -> PathBuf {
    common::fixture("dust3r_tiny_linear")
}

fn scratch(name: &str) -> PathBuf {
    common::scratch("model-load", name)
}

/// Writes a model folder whose tensors are the fixture's after `edit` (name → (shape, f32 data)).
fn edited_model(name: &str, config: &str, edit: impl FnOnce(&mut Vec<(String, Vec<usize>, Vec<f32>)>)) -> PathBuf {
    let bytes = std::fs::read(fixture().join("model.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<(String, Vec<usize>, Vec<f32>)> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| (n, v.shape().to_vec(), bytemuck::pod_collect_to_vec(v.data())))
        .collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    edit(&mut tensors);
    let dir = scratch(name);
    write_tensors(&dir.join("model.safetensors"), &tensors, None);
    std::fs::write(dir.join("config.json"), config).unwrap();
    dir
}

fn write_tensors(path: &Path, tensors: &[(String, Vec<usize>, Vec<f32>)], meta: Option<HashMap<String, String>>) {
    let views: Vec<(String, TensorView)> = tensors
        .iter()
        .map(|(n, s, d)| {
            (
                n.clone(),
                TensorView::new(safetensors::Dtype::F32, s.clone(), bytemuck::cast_slice(d)).unwrap(),
            )
        })
        .collect();
    safetensors::serialize_to_file(views, meta, path).unwrap();
}

fn config() -> String {
    std::fs::read_to_string(fixture().join("config.json")).unwrap()
}

fn load_err(path: &Path) -> String {
    let (_g, device) = test_device();
    match Network::load(&device, path, LoadOptions::default()) {
        Ok(_) => panic!("{} loaded but should not", path.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_truncated_safetensors_file_is_named() {
    let dir = scratch("truncated");
    let bytes = std::fs::read(fixture().join("model.safetensors")).unwrap();
    std::fs::write(dir.join("model.safetensors"), &bytes[..bytes.len() - 1000]).unwrap();
    std::fs::write(dir.join("config.json"), config()).unwrap();
    let e = load_err(&dir);
    assert!(
        e.contains("model.safetensors") && e.contains("not a valid safetensors"),
        "{e}"
    );
}

#[test]
fn a_missing_tensor_is_named_with_its_dotted_name() {
    let dir = edited_model("missing", &config(), |t| {
        t.retain(|(n, _, _)| n != "dec_blocks2.1.norm_y.bias")
    });
    let e = load_err(&dir);
    assert!(e.contains("dec_blocks2.1.norm_y.bias") && e.contains("missing"), "{e}");
}

#[test]
fn a_mis_shaped_tensor_is_named_with_both_shapes() {
    let dir = edited_model("misshaped", &config(), |t| {
        let e = t
            .iter_mut()
            .find(|(n, _, _)| n == "enc_blocks.1.mlp.fc1.weight")
            .unwrap();
        e.1 = vec![256, 64];
        e.2.truncate(256 * 64);
    });
    let e = load_err(&dir);
    assert!(
        e.contains("enc_blocks.1.mlp.fc1.weight") && e.contains("[256, 64]") && e.contains("[512, 128]"),
        "{e}"
    );
}

#[test]
fn a_config_that_contradicts_the_tensors_names_the_first_mismatch() {
    let dir = edited_model(
        "contradicts",
        &config().replace("\"enc_embed_dim\": 128", "\"enc_embed_dim\": 64"),
        |_| {},
    );
    let e = load_err(&dir);
    assert!(
        e.contains("patch_embed.proj.weight") && e.contains("[128, 3, 16, 16]") && e.contains("[64, 3, 16, 16]"),
        "{e}"
    );
}

#[test]
fn a_checkpoint_of_another_architecture_is_rejected() {
    // DPT config over linear-head weights: the DPT tensors are missing.
    let dir = edited_model("dpt-on-linear", &config().replace("\"linear\"", "\"dpt\""), |_| {});
    let e = load_err(&dir);
    assert!(e.contains("downstream_head1.dpt.") && e.contains("missing"), "{e}");
    // Extra modules (e.g. Align3R's point-map branch) are not silently ignored.
    let dir = edited_model("extra", &config(), |t| {
        t.push(("dec_blocks_pc.0.norm1.weight".into(), vec![96], vec![1.0; 96]));
    });
    let e = load_err(&dir);
    assert!(
        e.contains("dec_blocks_pc.0.norm1.weight") && e.contains("does not use"),
        "{e}"
    );
}

#[test]
fn non_finite_weights_and_bad_configs_are_named() {
    let dir = edited_model("nan", &config(), |t| {
        t.iter_mut().find(|(n, _, _)| n == "enc_norm.bias").unwrap().2[3] = f32::NAN;
    });
    let e = load_err(&dir);
    assert!(e.contains("enc_norm.bias") && e.contains("non-finite"), "{e}");
    let dir = edited_model("badjson", "{\"enc_depth\": 2,", |_| {});
    let e = load_err(&dir);
    assert!(e.contains("config.json"), "{e}");
    let e = load_err(&scratch("empty"));
    assert!(e.contains("config.json"), "{e}");
}

#[test]
fn a_single_file_model_with_config_metadata_equals_the_folder() {
    let bytes = std::fs::read(fixture().join("model.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let tensors: Vec<(String, Vec<usize>, Vec<f32>)> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| (n, v.shape().to_vec(), bytemuck::pod_collect_to_vec(v.data())))
        .collect();
    let dir = scratch("single");
    let file = dir.join("tiny.safetensors");
    write_tensors(&file, &tensors, Some(HashMap::from([("config".to_string(), config())])));
    let (_g, device) = test_device();
    let a = Network::load(&device, &fixture(), LoadOptions::default()).unwrap();
    let b = Network::load(&device, &file, LoadOptions::default()).unwrap();
    assert_eq!(a.cfg, b.cfg);
    let mut rng = Rng::new(9);
    let (x, y) = (rng.tensor(&[48, 64, 3], -1.0, 1.0), rng.tensor(&[48, 64, 3], -1.0, 1.0));
    assert_eq!(
        a.pair(&x, &y, false).unwrap().pts3d.data,
        b.pair(&x, &y, false).unwrap().pts3d.data
    );
    drop((a, b, _g));
    // Without the metadata key the error says what is needed.
    write_tensors(&file, &tensors, None);
    let e = load_err(&file);
    assert!(e.contains("config"), "{e}");
}

#[test]
fn bad_image_shapes_are_errors() {
    let (_g, device) = test_device();
    let m = Network::load(&device, &fixture(), LoadOptions::default()).unwrap();
    let mut rng = Rng::new(2);
    let ok = rng.tensor(&[48, 64, 3], -1.0, 1.0);
    let e = m
        .pair(&rng.tensor(&[40, 64, 3], -1.0, 1.0), &ok, false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("view1.img") && e.contains("multiples of the patch size"),
        "{e}"
    );
    let e = m
        .pair(&ok, &rng.tensor(&[48, 64, 4], -1.0, 1.0), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("view2.img"), "{e}");
    let mut nan = ok.clone();
    nan.data[5] = f32::NAN;
    let e = m.pair(&nan, &ok, false).unwrap_err().to_string();
    assert!(e.contains("view1.img"), "{e}");
}
