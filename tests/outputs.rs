//! Output writers: NPY and safetensors round trips, previews, and the all-or-nothing writer.

mod common;
use common::read_npy;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use huprior3r::outputs::{
    conf_preview_png, depth_preview_png, npy_header, write_all_atomically, write_npy, write_safetensors, FileWriter,
};
use huprior3r::{Error, HostTensor};

struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let d = std::env::temp_dir().join(format!("huprior3r-test-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn ramp(shape: &[usize]) -> HostTensor {
    let n: usize = shape.iter().product();
    HostTensor::new(shape, (0..n).map(|i| i as f32 * 0.25 - 3.0).collect()).unwrap()
}

#[test]
fn npy_round_trip() {
    let dir = TempDir::new("out-npy");
    for shape in [vec![2, 3, 4], vec![5], vec![1, 1], vec![0, 3], vec![7, 11, 3]] {
        let mut t = ramp(&shape);
        if let Some(x) = t.data.get_mut(1) {
            *x = f32::NAN;
        }
        let p = dir.path("x.npy");
        write_npy(&p, &t).unwrap();
        let (descr, fortran, s, data) = read_npy(&p);
        assert_eq!(descr, "<f4");
        assert!(!fortran);
        assert_eq!(s, shape);
        assert_eq!(data.len(), t.data.len());
        assert!(data.iter().zip(&t.data).all(|(a, b)| a.to_bits() == b.to_bits()));
    }
    assert_eq!(listing(&dir.0), vec!["x.npy"], "no temp files left behind");
    let h = String::from_utf8_lossy(&npy_header(&[5])).into_owned();
    assert!(h.contains("'shape': (5,), }"), "{h}");
    let h = String::from_utf8_lossy(&npy_header(&[288, 512, 3])).into_owned();
    assert!(
        h.contains("{'descr': '<f4', 'fortran_order': False, 'shape': (288, 512, 3), }"),
        "{h}"
    );
}

#[test]
fn npy_bad_tensor_and_bad_dir_leave_nothing() {
    let dir = TempDir::new("out-npybad");
    let bad = HostTensor {
        shape: vec![2, 2],
        data: vec![1.0; 3],
    };
    assert!(write_npy(&dir.path("bad.npy"), &bad).is_err());
    match write_npy(&dir.path("no/such/dir/x.npy"), &ramp(&[2])) {
        Err(Error::Io { path, .. }) => assert!(path.contains("x.npy"), "{path}"),
        other => panic!("expected Error::Io, got {other:?}"),
    }
    assert!(listing(&dir.0).is_empty());
}

#[test]
fn safetensors_round_trip() {
    let dir = TempDir::new("out-st");
    let p = dir.path("pair.safetensors");
    let a = ramp(&[3, 4, 3]);
    let b = ramp(&[3, 4]);
    let meta = HashMap::from([("model".to_string(), "tiny".to_string())]);
    write_safetensors(&p, &[("pts3d_1", &a), ("conf_1", &b)], Some(meta)).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut names = st.names();
    names.sort();
    assert_eq!(names, vec!["conf_1", "pts3d_1"]);
    for (name, t) in [("pts3d_1", &a), ("conf_1", &b)] {
        let v = st.tensor(name).unwrap();
        assert_eq!(v.dtype(), safetensors::Dtype::F32);
        assert_eq!(v.shape(), &t.shape[..]);
        let data: Vec<f32> = v
            .data()
            .chunks(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(data, t.data);
    }
    let (_, md) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    assert_eq!(md.metadata().as_ref().unwrap()["model"], "tiny");
    assert_eq!(listing(&dir.0), vec!["pair.safetensors"]);
}

#[test]
fn previews_are_pngs_of_the_map_size_and_nan_safe() {
    let dir = TempDir::new("out-png");
    let (h, w) = (6, 9);
    let mut depth = ramp(&[h, w]);
    depth.data.iter_mut().for_each(|x| *x += 4.0);
    depth.data[0] = f32::NAN;
    depth.data[1] = f32::INFINITY;
    depth.data[5] = 1e30; // an outlier the percentile clip ignores
    let p = dir.path("depth.png");
    depth_preview_png(&p, &depth).unwrap();
    let dynimg = image::open(&p).unwrap();
    assert_eq!(dynimg.color(), image::ColorType::Rgb8, "colour preview");
    let rgb = dynimg.to_rgb8();
    assert_eq!(rgb.get_pixel(0, 0).0, [0, 0, 0], "NaN is black");
    // viridis ends: near (bright) is yellow, far is dark purple
    let (near, far) = (rgb.get_pixel(2, 0).0, rgb.get_pixel(8, 5).0);
    assert!(
        near[0] > 200 && near[1] > 200 && near[2] < 80,
        "near is yellow: {near:?}"
    );
    assert!(far[2] > far[1] && far[0] < 90, "far is purple: {far:?}");
    let img = dynimg.into_luma8();
    assert_eq!(img.dimensions(), (w as u32, h as u32));
    assert_eq!(img.get_pixel(0, 0).0[0], 0, "NaN is black");
    assert_eq!(img.get_pixel(1, 0).0[0], 0, "Inf is black");
    assert!(
        img.get_pixel(2, 0).0[0] > img.get_pixel(8, 5).0[0],
        "near is brighter than far"
    );

    let conf = HostTensor::new(&[h, w], (0..h * w).map(|i| 1.0 + i as f32).collect()).unwrap();
    let q = dir.path("conf.png");
    conf_preview_png(&q, &conf).unwrap();
    let img = image::open(&q).unwrap().into_luma8();
    assert_eq!(img.dimensions(), (w as u32, h as u32));
    assert!(
        img.get_pixel(8, 5).0[0] > img.get_pixel(0, 0).0[0],
        "confident is brighter"
    );

    // All-NaN and constant maps still produce images; wrong ranks are errors.
    depth_preview_png(&p, &HostTensor::new(&[2, 2], vec![f32::NAN; 4]).unwrap()).unwrap();
    conf_preview_png(&q, &HostTensor::new(&[2, 2], vec![3.0; 4]).unwrap()).unwrap();
    assert!(depth_preview_png(&p, &ramp(&[2, 2, 3])).is_err());
    assert!(conf_preview_png(&q, &ramp(&[0, 4])).is_err());
    assert_eq!(listing(&dir.0), vec!["conf.png", "depth.png"]);
}

#[test]
fn atomic_writer_all_succeed() {
    let dir = TempDir::new("out-atomic-ok");
    let out = dir.path("result");
    let a = ramp(&[4, 5]);
    let files: Vec<(String, FileWriter)> = vec![
        ("depth.npy".into(), Box::new(|p: &Path| write_npy(p, &a))),
        ("depth.png".into(), Box::new(|p: &Path| depth_preview_png(p, &a))),
        (
            "pair.safetensors".into(),
            Box::new(|p: &Path| write_safetensors(p, &[("d", &a)], None)),
        ),
    ];
    write_all_atomically(&out, files).unwrap();
    assert_eq!(listing(&out), vec!["depth.npy", "depth.png", "pair.safetensors"]);
    assert_eq!(read_npy(&out.join("depth.npy")).3, a.data);
}

#[test]
fn atomic_writer_failure_leaves_nothing_new() {
    let dir = TempDir::new("out-atomic-fail");
    let out = dir.path("result");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "old").unwrap();
    let a = ramp(&[4, 5]);
    let files: Vec<(String, FileWriter)> = vec![
        ("depth.npy".into(), Box::new(|p: &Path| write_npy(p, &a))),
        (
            "boom.npy".into(),
            Box::new(|_: &Path| {
                Err(Error::Input {
                    name: "test writer".into(),
                    msg: "writer failed".into(),
                })
            }),
        ),
        ("late.npy".into(), Box::new(|p: &Path| write_npy(p, &a))),
    ];
    let err = write_all_atomically(&out, files).unwrap_err();
    assert!(err.to_string().contains("writer failed"), "{err}");
    assert_eq!(listing(&out), vec!["keep.txt"], "no new files, no .partial dir");

    // A writer that reports success without creating its file is a failure too.
    let files: Vec<(String, FileWriter)> = vec![
        ("depth.npy".into(), Box::new(|p: &Path| write_npy(p, &a))),
        ("ghost.npy".into(), Box::new(|_: &Path| Ok(()))),
    ];
    assert!(write_all_atomically(&out, files).is_err());
    assert_eq!(listing(&out), vec!["keep.txt"]);

    // A missing out_dir that the failing call created is removed again.
    let fresh = dir.path("fresh/nested");
    let files: Vec<(String, FileWriter)> = vec![(
        "x.npy".into(),
        Box::new(|_: &Path| {
            Err(Error::Input {
                name: "test writer".into(),
                msg: "no".into(),
            })
        }),
    )];
    assert!(write_all_atomically(&fresh, files).is_err());
    assert!(!fresh.exists());
}

#[test]
fn atomic_writer_panicking_writer_cleans_up() {
    let dir = TempDir::new("out-atomic-panic");
    let out = dir.path("result");
    let r = std::panic::catch_unwind(|| {
        let files: Vec<(String, FileWriter)> = vec![("p.npy".into(), Box::new(|_: &Path| panic!("writer panicked")))];
        let _ = write_all_atomically(&out, files);
    });
    assert!(r.is_err());
    assert!(listing(&out).is_empty(), "staging dir removed on unwind");
}

#[test]
fn atomic_writer_rejects_bad_names() {
    let dir = TempDir::new("out-atomic-names");
    let out = dir.path("result");
    for bad in ["", ".", "..", "a/b.npy", "../x.npy"] {
        let files: Vec<(String, FileWriter)> = vec![(bad.into(), Box::new(|_: &Path| Ok(())))];
        assert!(write_all_atomically(&out, files).is_err(), "{bad:?}");
    }
    let files: Vec<(String, FileWriter)> = vec![
        ("a.npy".into(), Box::new(|_: &Path| Ok(()))),
        ("a.npy".into(), Box::new(|_: &Path| Ok(()))),
    ];
    assert!(write_all_atomically(&out, files).is_err());
    assert!(!out.exists());
}
