#!/usr/bin/env python3
"""Reads a COLMAP text model written by huprior3r's exporter with pycolmap (COLMAP's own reader
and camera models) and writes what it sees: each camera's model and parameters, each image's
world-to-camera rotation matrix and translation, and each 3-D point with its track and its
projection into the track's image by pycolmap's camera (pixel centres at +0.5).
`tests/exports.rs` compares its own parse of the same files against this.

    pip install pycolmap numpy
    HUPRIOR3R_BLESS=1 cargo test --release --test exports a_fixed_colmap   # rewrites the model
    python3 tools/reference/check_colmap.py tests/fixtures/colmap tests/fixtures/colmap/pycolmap.json
"""
import json
import sys

import numpy as np
import pycolmap


def main(model_dir, out_path):
    rec = pycolmap.Reconstruction(model_dir)
    cams = {
        str(cid): {"model": c.model.name, "width": c.width, "height": c.height, "params": list(map(float, c.params))}
        for cid, c in rec.cameras.items()
    }
    images = {}
    for iid, im in rec.images.items():
        pose = im.cam_from_world() if callable(im.cam_from_world) else im.cam_from_world
        images[str(iid)] = {
            "name": im.name,
            "camera_id": im.camera_id,
            "R": np.asarray(pose.rotation.matrix()).tolist(),
            "t": np.asarray(pose.translation).tolist(),
            "points2D": [[float(p.xy[0]), float(p.xy[1]), int(p.point3D_id)] for p in im.points2D],
        }
    points = {}
    for pid, p in rec.points3D.items():
        el = p.track.elements[0]
        im = rec.images[el.image_id]
        pose = im.cam_from_world() if callable(im.cam_from_world) else im.cam_from_world
        xy = rec.cameras[im.camera_id].img_from_cam(pose * p.xyz)
        points[str(pid)] = {
            "xyz": np.asarray(p.xyz).tolist(),
            "rgb": np.asarray(p.color).tolist(),
            "track": [[int(e.image_id), int(e.point2D_idx)] for e in p.track.elements],
            "projected": np.asarray(xy).ravel()[:2].tolist(),
        }
    out = {"pycolmap": pycolmap.__version__, "cameras": cams, "images": images, "points3D": points}
    with open(out_path, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print(f"{model_dir}: {len(cams)} cameras, {len(images)} images, {len(points)} points read by pycolmap {pycolmap.__version__} -> {out_path}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
