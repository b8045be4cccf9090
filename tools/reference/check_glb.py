#!/usr/bin/env python3
"""Reads a GLB written by huprior3r's writer with trimesh (an independent glTF 2.0 reader) and
writes what trimesh sees: every geometry's kind, vertices and colours, and the first camera's apex
and far end. `tests/exports.rs` compares its own parse of the same file against this.

    pip install trimesh numpy
    HUPRIOR3R_BLESS=1 cargo test --release --test exports a_fixed_scene   # rewrites small.glb
    python3 tools/reference/check_glb.py tests/fixtures/glb/small.glb tests/fixtures/glb/small_trimesh.json
"""
import json
import sys

import numpy as np
import trimesh


def main(glb_path, out_path):
    scene = trimesh.load(glb_path, force="scene")
    geoms = {}
    for name, g in scene.geometry.items():
        entry = {"kind": type(g).__name__, "vertices": np.asarray(g.vertices, dtype=np.float64).tolist()}
        if isinstance(g, trimesh.PointCloud):
            entry["colors"] = np.asarray(g.colors, dtype=np.int64).tolist()
        geoms[name] = entry
    # node transforms: the writer puts every geometry at the identity
    for node in scene.graph.nodes_geometry:
        transform, _ = scene.graph[node]
        assert np.allclose(transform, np.eye(4)), (node, transform)
    cam = np.asarray(scene.geometry["camera_0000"].vertices)
    out = {
        "trimesh": trimesh.__version__,
        "geometry": geoms,
        "camera_0000_apex": cam[0].tolist(),
        "camera_0000_far_z": float(cam[1:, 2].mean()),
    }
    with open(out_path, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print(f"{glb_path}: {len(geoms)} geometries read by trimesh {trimesh.__version__} -> {out_path}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
