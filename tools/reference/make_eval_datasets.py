"""Write tiny GTA-IM, BEHAVE and BEDLAM sequences in each dataset's own on-disk layout, each with a
reconstruction folder to score, and the scores numpy computes for it (tests/eval_run.rs).

    python3 tools/reference/make_eval_datasets.py [--out tests/fixtures]

Layouts (docs/pipeline.md §6), every file as the dataset ships it, at a few frames of 64×36 / 64×48:
- GTA-IM `<seq>/`: `%05d.jpg` colour, `%05d.png` depth (the 3-channel encoding `read_depthmap`
  decodes), `%05d_id.png` instance map (`generate_id_map`'s 24-bit ids), `info_frames.npz`
  (`np.savez` of `joints_2d`, `joints_3d_cam`, `joints_3d_world`, `world2cam_trans` for row vectors,
  `intrinsics`, as `gen_npz.py` writes them), `info_frames.pickle` and its `info_frames.json` export
  (per-frame `cam_near_clip`, `cam_far_clip`, `cam_field_of_view`).
- BEHAVE `sequences/<Date>_<Sub>_<obj>/`: `info.json` (paths relative to the sequence, as `SeqInfo`),
  `t*.000/k1.color.jpg`, `k1.depth.png` (uint16 mm), `k1.person_mask.jpg`; `calibs/intrinsics/1/
  calibration.json` (Azure Kinect `color`/`depth` blocks, as `KinectCalib` reads them).
- BEDLAM `<scene>/`: `png/<seq>/<seq>_%04d.png`, `depth/<seq>/<seq>_%04d_depth.npy` (the EXR's
  `Depth` channel, centimetres, as float32 [H,W]), `masks/<seq>/<seq>_%04d_env.png` (environment 255,
  people 0), `ground_truth/camera/<seq>_camera.csv` (x, y, z cm; yaw, pitch, roll deg; focal_length mm).

Each fixture's `pred/` is a reconstruction folder (`depth_%04d.npy` at the ground truth's size,
`poses_tum.txt`, `intrinsics.json` with `K_original`) and `expected.json` holds what numpy computes
from the dataset files with the datasets' own readers' conventions: depth (median alignment, the
protocol's caps) over the frame and inside the human mask at the frame's scale, evo-style Sim(3)
ATE and Δ=1 RTE/RRE, and the focal error.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import pickle

import cv2
import numpy as np
from PIL import Image

N = 4  # frames per sequence


# ---------------------------------------------------------------- the datasets' own readers


def gta_read_depthmap(name, near, far):
    """GTA-IM gta_utils.read_depthmap."""
    depth = cv2.imread(name)
    depth = np.concatenate((depth, np.zeros_like(depth[:, :, 0:1], dtype=np.uint8)), axis=2)
    depth.dtype = np.uint32
    depth = 0.05 * 1000 / depth.astype("float")
    return near * far / (near + depth * (far - near))


def gta_generate_id_map(path):
    """GTA-IM gta_utils.generate_id_map."""
    id_map = cv2.imread(path, -1)
    h, w, _ = id_map.shape
    id_map = np.concatenate((id_map, np.zeros((h, w, 1), dtype=np.uint8)), axis=2)
    id_map.dtype = np.uint32
    return id_map[:, :, 0]


def behave_mask(path):
    """BEHAVE FrameDataReader.get_mask (ret_bool)."""
    return cv2.imread(path, cv2.IMREAD_GRAYSCALE) > 127


# ---------------------------------------------------------------- scoring (MonST3R / evo)


def lower_median(v):
    v = np.sort(v)
    return v[(len(v) - 1) // 2]


def depth_metrics(p, g):
    ratio = np.maximum(np.maximum(p, 1e-5) / g, g / np.maximum(p, 1e-5))
    e = p - g
    return dict(abs_rel=float(np.mean(np.abs(e) / g)), sq_rel=float(np.mean(e * e / g)),
                rmse=float(np.sqrt(np.mean(e * e))),
                log_rmse=float(np.sqrt(np.mean((np.log(np.maximum(p, 1e-5)) - np.log(g)) ** 2))),
                delta1=float(np.mean(ratio < 1.25)), delta2=float(np.mean(ratio < 1.25 ** 2)),
                delta3=float(np.mean(ratio < 1.25 ** 3)), valid_pixels=int(g.size))


def score_depth(pred, gt, human, lo, hi):
    """pred, gt [T,H,W] float32; valid lo < gt < hi; one median scale per sequence."""
    gt = gt.astype(np.float64)
    pred = pred.astype(np.float64)
    valid = (gt > lo) & np.isfinite(gt)
    if hi is not None:
        valid &= gt < hi
    s = lower_median(gt[valid]) / lower_median(pred[valid])
    whole = depth_metrics(s * pred[valid], gt[valid])
    whole["scale"] = float(s)
    inside = valid & human
    hum = depth_metrics(s * pred[inside], gt[inside])
    return whole, hum


def umeyama(x, y):
    """evo geometry.umeyama_alignment with scale: y ≈ c·R·x + t (x, y: 3×n)."""
    m, n = x.shape
    mx, my = x.mean(axis=1), y.mean(axis=1)
    sx = np.mean(np.linalg.norm(x - mx[:, None], axis=0) ** 2)
    cov = (y - my[:, None]) @ (x - mx[:, None]).T / n
    u, d, v = np.linalg.svd(cov)
    s = np.eye(m)
    if np.linalg.det(u) * np.linalg.det(v) < 0.0:
        s[m - 1, m - 1] = -1
    r = u @ s @ v
    c = np.trace(np.diag(d) @ s) / sx
    return r, my - c * r @ mx, c


def rmse(v):
    return float(np.sqrt(np.mean(np.square(v))))


def score_poses(gt, est):
    """gt, est: lists of 4×4 c2w, paired by index. evo APE (translation) after Sim(3), RPE Δ=1."""
    x = np.stack([p[:3, 3] for p in est], 1)
    y = np.stack([p[:3, 3] for p in gt], 1)
    r, t, c = umeyama(x, y)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = r, t
    al = []
    for p in est:
        q = p.copy()
        q[:3, 3] *= c
        al.append(T @ q)
    ate = [np.linalg.norm(a[:3, 3] - g[:3, 3]) for a, g in zip(al, gt)]
    rte, rre = [], []
    for i in range(len(gt) - 1):
        e = np.linalg.inv(np.linalg.inv(gt[i]) @ gt[i + 1]) @ (np.linalg.inv(al[i]) @ al[i + 1])
        rte.append(np.linalg.norm(e[:3, 3]))
        rre.append(np.degrees(np.arccos(np.clip((np.trace(e[:3, :3]) - 1) / 2, -1, 1))))
    return dict(ate=rmse(ate), rte=rmse(rte), rre=rmse(rre), scale=float(c), poses=len(gt))


# ---------------------------------------------------------------- shared scene


def rot(ax, a):
    c, s = np.cos(a), np.sin(a)
    if ax == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if ax == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def trajectory(n, seed):
    """n camera-to-world poses along an arc, turning."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        p = np.eye(4)
        p[:3, :3] = rot("y", 0.08 * i + 0.02 * rng.standard_normal()) @ rot("x", 0.03 * i)
        p[:3, 3] = [0.3 * i, 0.05 * i * i, 0.1 * np.sin(i)]
        out.append(p)
    return out


def perturbed_estimate(gt, seed):
    """A Sim(3) image of the ground truth (scale 0.4, a rotation, a shift) with noise."""
    rng = np.random.default_rng(seed)
    S = np.eye(4)
    S[:3, :3] = rot("z", 0.7) @ rot("x", -0.3)
    S[:3, 3] = [1.0, -2.0, 0.5]
    out = []
    for p in gt:
        q = S @ p
        q[:3, 3] *= 0.4
        q[:3, 3] += 0.01 * rng.standard_normal(3)
        q[:3, :3] = q[:3, :3] @ rot("z", 0.01 * rng.standard_normal())
        out.append(q)
    return out


def scene_depth(h, w, i, person):
    """A slanted wall with a person (x0, x1, y0, y1) standing in front."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    d = 3.0 + 0.03 * xx + 0.02 * yy + 0.1 * i
    x0, x1, y0, y1 = person
    m = np.zeros((h, w), bool)
    m[y0:y1, x0 + i:x1 + i] = True
    d[m] = 1.6 + 0.01 * yy[m] + 0.05 * i
    return d, m


def colour(h, w, i, seed):
    rng = np.random.default_rng(seed + i)
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([(xx * 4 + i * 9) % 256, (yy * 5) % 256, ((xx ^ yy) * 3) % 256], -1)
    return np.clip(base + rng.integers(0, 40, (h, w, 3)), 0, 255).astype(np.uint8)


def prediction(gt, seed):
    """A depth prediction: the ground truth at scale 0.5 with multiplicative noise, filled where
    the ground truth is invalid."""
    rng = np.random.default_rng(seed)
    g = np.where(np.isfinite(gt) & (gt > 0) & (gt < 50), gt, 5.0)
    return (0.5 * g * (1 + 0.08 * rng.standard_normal(gt.shape))).astype(np.float32)


def write_pred(d, pred, est, ks, f_err):
    os.makedirs(d, exist_ok=True)
    for k, p in enumerate(pred):
        np.save(os.path.join(d, f"depth_{k:04d}.npy"), p.astype(np.float32))
    with open(os.path.join(d, "poses_tum.txt"), "w") as fh:
        for k, p in enumerate(est):
            q = rot_to_quat(p[:3, :3])
            fh.write(f"{k} {p[0, 3]:.12f} {p[1, 3]:.12f} {p[2, 3]:.12f} {q[0]:.12f} {q[1]:.12f} {q[2]:.12f} {q[3]:.12f}\n")
    intr = []
    for k, K in enumerate(ks):
        Ko = K.copy()
        Ko[0, 0] *= 1 + f_err[k]
        Ko[1, 1] *= 1 + f_err[k]
        intr.append({"frame": str(k), "K_original": Ko.tolist()})
    json.dump(intr, open(os.path.join(d, "intrinsics.json"), "w"), indent=1)


def rot_to_quat(r):
    """x, y, z, w of a rotation matrix (Shepperd)."""
    t = np.trace(r)
    if t > 0:
        s = np.sqrt(t + 1) * 2
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(1 + r[i, i] - r[j, j] - r[k, k]) * 2
        q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
    return q


def focal_errors(seed):
    return list(np.random.default_rng(seed).uniform(-0.1, 0.1, N))


def expected(path, whole, hum, poses, f_err, protocol, lo, hi, extra):
    json.dump(dict(protocol=protocol, align="median", min_depth=lo, max_depth=hi, depth=whole, depth_human=hum,
                   pose=poses, focal_rel_err=float(np.mean(np.abs(f_err))), **extra),
              open(path, "w"), indent=1)


# ---------------------------------------------------------------- GTA-IM


def make_gtaim(root):
    seq = os.path.join(root, "eval_gtaim", "2020-06-04-23-08-16")
    os.makedirs(seq, exist_ok=True)
    h, w, fov = 36, 64, 50.0
    near, far = 0.15, 800.0
    gt_c2w = trajectory(N, 1)
    f = h / (2 * np.tan(np.radians(fov) / 2))  # get_focal_length at this frame height
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])
    info, j2d, depth_gt, masks = [], [], [], []
    for i in range(N):
        d, m = scene_depth(h, w, i, (20, 34, 6, 34))
        d[0:4, 50:60] = 35.0  # a window beyond the 20 m cap
        ndc = (near * far / d - near) / (far - near)
        v = np.round(50.0 / ndc).astype(np.uint32)
        v[30:, 0:6] = 0  # no depth (sky): v = 0 decodes as 0
        bgr = np.stack([v & 255, (v >> 8) & 255, (v >> 16) & 255], -1).astype(np.uint8)
        cv2.imwrite(os.path.join(seq, f"{i:05d}.png"), bgr)
        ids = np.full((h, w), 0x0A141E, np.uint32)  # the room
        ids[25:, 40:] = 0x334455  # a sofa
        ids[m] = 0xC86432  # the person
        cv2.imwrite(os.path.join(seq, f"{i:05d}_id.png"),
                    np.stack([ids & 255, (ids >> 8) & 255, (ids >> 16) & 255], -1).astype(np.uint8))
        cv2.imwrite(os.path.join(seq, f"{i:05d}.jpg"), colour(h, w, i, 10)[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])
        head = np.array([27.0 + i + 0.7, 8.9])  # inside the person, fractional
        joints = np.tile(head, (21, 1)) + np.arange(21)[:, None] * np.array([0.0, 1.0])
        j2d.append(joints)
        info.append(dict(cam_near_clip=near, cam_far_clip=far, cam_field_of_view=fov))
    w2c = np.stack([np.linalg.inv(p.T) for p in gt_c2w])  # gen_npz: inv(cam_extr_ref.T)
    np.savez(os.path.join(seq, "info_frames.npz"), joints_2d=np.stack(j2d), joints_3d_cam=np.zeros((N, 21, 3)),
             joints_3d_world=np.zeros((N, 21, 3)), world2cam_trans=w2c, intrinsics=np.stack([K] * N))
    pickle.dump(info, open(os.path.join(seq, "info_frames.pickle"), "wb"))
    json.dump(info, open(os.path.join(seq, "info_frames.json"), "w"), indent=1)
    # numpy, from the files, as the official tools read them
    npz = np.load(os.path.join(seq, "info_frames.npz"))
    infos = pickle.load(open(os.path.join(seq, "info_frames.pickle"), "rb"))
    for i in range(N):
        dm = gta_read_depthmap(os.path.join(seq, f"{i:05d}.png"), infos[i]["cam_near_clip"], infos[i]["cam_far_clip"])
        dm = dm[:, :, 0]  # read_depthmap keeps the uint32 view's [H, W, 1]
        depth_gt.append(np.where(np.isfinite(dm), dm, 0).astype(np.float32))
        id_map = gta_generate_id_map(os.path.join(seq, f"{i:05d}_id.png"))
        p = npz["joints_2d"][i, 0]
        hid = id_map[np.clip(int(p[1]), 0, h - 1), np.clip(int(p[0]), 0, w - 1)]
        masks.append(id_map == hid)
    gt = np.stack(depth_gt)
    human = np.stack(masks)
    pred = prediction(gt, 2)
    est = perturbed_estimate(gt_c2w, 3)
    c2w_read = [np.linalg.inv(W).T for W in npz["world2cam_trans"]]
    fe = focal_errors(4)
    write_pred(os.path.join(root, "eval_gtaim", "pred"), pred, est, list(npz["intrinsics"]), fe)
    whole, hum = score_depth(pred, gt, human, 0.0, 20.0)
    expected(os.path.join(root, "eval_gtaim", "expected.json"), whole, hum, score_poses(c2w_read, est), fe,
             "gtaim", 0.0, 20.0, dict(human_pixels=int(human.sum()), sequence="2020-06-04-23-08-16",
                  frames=[f"{i:05d}" for i in range(N)]))


# ---------------------------------------------------------------- BEHAVE


def make_behave(root):
    base = os.path.join(root, "eval_behave")
    name = "Date03_Sub03_boxlong"
    seq = os.path.join(base, "sequences", name)
    os.makedirs(seq, exist_ok=True)
    h, w = 48, 64
    calib = os.path.join(base, "calibs", "intrinsics", "1")
    os.makedirs(calib, exist_ok=True)
    kin = dict(fx=61.3, fy=61.2, cx=31.7, cy=24.4, width=w, height=h,
               opencv=[31.7, 24.4, 61.3, 61.2, 0.5, -2.6, 1.5, 0.4, -2.4, 1.4, 0.0, 0.0, -0.0001, 0.0003])
    json.dump(dict(color=kin, depth=dict(kin, cx=32.1, cy=23.8),
                   color_to_depth=dict(rotation=np.eye(3).ravel().tolist(), translation=[-32.0, -2.0, 4.0]),
                   depth_to_color=dict(rotation=np.eye(3).ravel().tolist(), translation=[32.0, 2.0, -4.0])),
              open(os.path.join(calib, "calibration.json"), "w"), indent=1)
    cfg = os.path.join(base, "calibs", "Date03", "config", "1")
    os.makedirs(cfg, exist_ok=True)
    json.dump(dict(rotation=np.eye(3).ravel().tolist(), translation=[0.0, 0.0, 0.0]),
              open(os.path.join(cfg, "config.json"), "w"), indent=1)
    json.dump(dict(config="../../calibs/Date03/config", intrinsic="../../calibs/intrinsics", cat="boxlong",
                   gender="male", empty=None, kinects=[0, 1, 2, 3], beta=None),
              open(os.path.join(seq, "info.json"), "w"), indent=2)
    stamps = ["t0003.000", "t0003.033", "t0003.067", "t0003.100"]
    for i, t in enumerate(stamps):
        fd = os.path.join(seq, t)
        os.makedirs(fd, exist_ok=True)
        d, m = scene_depth(h, w, i, (22, 38, 8, 46))
        mm = np.round(d * 1000).astype(np.uint16)
        mm[0:3, :] = 0  # Kinect holes
        mm[20:24, 5:9] = 0
        cv2.imwrite(os.path.join(fd, "k1.depth.png"), mm)
        Image.fromarray(colour(h, w, i, 20)).save(os.path.join(fd, "k1.color.jpg"), quality=90)
        Image.fromarray((m * 255).astype(np.uint8), "L").save(os.path.join(fd, "k1.person_mask.jpg"), quality=95)
    gt = np.stack([(cv2.imread(os.path.join(seq, t, "k1.depth.png"), cv2.IMREAD_UNCHANGED) / 1000.0).astype(np.float32)
                   for t in stamps])
    human = np.stack([behave_mask(os.path.join(seq, t, "k1.person_mask.jpg")) for t in stamps])
    assert (human == np.stack([np.asarray(Image.open(os.path.join(seq, t, "k1.person_mask.jpg")).convert("L")) > 127
                               for t in stamps])).all(), "PIL and cv2 disagree on the JPEG mask"
    pred = prediction(gt, 5)
    cal = json.load(open(os.path.join(calib, "calibration.json")))["color"]
    K = np.array([[cal["fx"], 0, cal["cx"]], [0, cal["fy"], cal["cy"]], [0, 0, 1.0]])
    fe = focal_errors(6)
    # a static Kinect: the reconstruction's poses are what it made of them; none is scored
    write_pred(os.path.join(base, "pred"), pred, trajectory(N, 7), [K] * N, fe)
    # the mean of fx and fy of the ground truth vs the scaled K: |(1+e)(fx+fy)/2 − (fx+fy)/2| / ((fx+fy)/2) = |e|
    whole, hum = score_depth(pred, gt, human, 0.0, None)
    expected(os.path.join(base, "expected.json"), whole, hum, None, fe, "behave", 0.0, None,
             dict(human_pixels=int(human.sum()), sequence=name, frames=stamps))


# ---------------------------------------------------------------- BEDLAM


def unreal_rows(c2w):
    """Camera CSV rows (x, y, z cm, yaw, pitch, roll deg) for OpenCV c2w poses, inverting CUT3R's
    conversion (R_cv = C·R_u·Cᵀ, t_cv = (y, −z, x)/100)."""
    C = np.array([[0, 1, 0], [0, 0, -1], [1, 0, 0.0]])
    rows = []
    for p in c2w:
        rcv = p[:3, :3].T  # w2c rotation
        ru = C.T @ rcv @ C  # R_roll · R_pitch · R_yaw(−yaw)
        # ru = Rx(roll) Ry(pitch) Rz(−yaw): solve the three angles
        pitch = np.arcsin(np.clip(ru[0, 2], -1, 1))
        yaw = np.arctan2(ru[0, 1], ru[0, 0])  # Rz(−yaw): [0,1] = sin(yaw)·cos(pitch)
        roll = np.arctan2(ru[1, 2] * -1, ru[2, 2])
        t = p[:3, 3] * 100
        rows.append([t[2], t[0], -t[1], np.degrees(yaw), np.degrees(pitch), np.degrees(roll)])
    return rows


def bedlam_c2w(x, y, z, yaw, pitch, roll):
    """CUT3R / Human3R preprocess_bedlam: cam_ext (w2c) = [R_cv | −R_cv·t_cv]; c2w its inverse."""
    yr, pr, rr = np.deg2rad([yaw, pitch, roll])
    R_yaw = np.array([[np.cos(-yr), -np.sin(-yr), 0], [np.sin(-yr), np.cos(-yr), 0], [0, 0, 1]])
    R_pitch = np.array([[np.cos(pr), 0, np.sin(pr)], [0, 1, 0], [-np.sin(pr), 0, np.cos(pr)]])
    R_roll = np.array([[1, 0, 0], [0, np.cos(rr), -np.sin(rr)], [0, np.sin(rr), np.cos(rr)]])
    C = np.array([[0, 1, 0], [0, 0, -1], [1, 0, 0]])
    rcv = C @ (R_roll @ R_pitch @ R_yaw) @ C.T
    tcv = np.array([y / 100.0, -z / 100.0, x / 100.0])
    ext = np.eye(4)
    ext[:3, :3] = rcv
    ext[:3, 3] = -rcv @ tcv
    return np.linalg.inv(ext)


def make_bedlam(root):
    scene_name = "20221010_3-10_500_batch01hand_zoom_suburb_d"
    seq = "seq_000000"
    scene = os.path.join(root, "eval_bedlam", scene_name)
    h, w = 36, 64
    for sub in ("png", "depth", "masks"):
        os.makedirs(os.path.join(scene, sub, seq), exist_ok=True)
    os.makedirs(os.path.join(scene, "ground_truth", "camera"), exist_ok=True)
    gt_c2w = trajectory(N, 8)
    rows = unreal_rows(gt_c2w)
    focal_mm = [52.0, 52.0, 54.0, 55.5]
    with open(os.path.join(scene, "ground_truth", "camera", f"{seq}_camera.csv"), "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["name", "x", "y", "z", "yaw", "pitch", "roll", "focal_length"])
        for i, r in enumerate(rows):
            wr.writerow([f"{seq}_{i:04d}"] + [f"{v:.10f}" for v in r] + [focal_mm[i]])
    for i in range(N):
        d, m = scene_depth(h, w, i, (18, 30, 4, 34))
        d[30:, 50:] = 250.0  # far background beyond the 200 m cap
        np.save(os.path.join(scene, "depth", seq, f"{seq}_{i:04d}_depth.npy"), (d * 100).astype(np.float32))
        env = np.where(m, 0, 255).astype(np.uint8)
        cv2.imwrite(os.path.join(scene, "masks", seq, f"{seq}_{i:04d}_env.png"), env)
        cv2.imwrite(os.path.join(scene, "png", seq, f"{seq}_{i:04d}.png"), colour(h, w, i, 30)[:, :, ::-1])
    # numpy, from the files, as CUT3R / Human3R read them
    frames = sorted(os.listdir(os.path.join(scene, "png", seq)))
    gt, human, ks, c2w = [], [], [], []
    cam = list(csv.DictReader(open(os.path.join(scene, "ground_truth", "camera", f"{seq}_camera.csv"))))
    for i, fn in enumerate(frames):
        stem = fn[:-4]
        gt.append((np.load(os.path.join(scene, "depth", seq, stem + "_depth.npy")).astype(np.float64) / 100.0)
                  .astype(np.float32))
        human.append((255 - cv2.imread(os.path.join(scene, "masks", seq, stem + "_env.png"), cv2.IMREAD_GRAYSCALE)) > 127)
        fl = float(cam[i]["focal_length"])
        ks.append(np.array([[fl / 36 * w, 0, w / 2], [0, fl / 20.25 * h, h / 2], [0, 0, 1.0]]))
        c2w.append(bedlam_c2w(*(float(cam[i][k]) for k in ("x", "y", "z", "yaw", "pitch", "roll"))))
    for a, b in zip(c2w, gt_c2w):
        assert np.abs(a - b).max() < 1e-8, "the camera CSV does not give back the trajectory"
    gt, human = np.stack(gt), np.stack(human)
    pred = prediction(gt, 9)
    est = perturbed_estimate(c2w, 10)
    fe = focal_errors(11)
    write_pred(os.path.join(root, "eval_bedlam", "pred"), pred, est, ks, fe)
    whole, hum = score_depth(pred, gt, human, 0.0, 200.0)
    expected(os.path.join(root, "eval_bedlam", "expected.json"), whole, hum, score_poses(c2w, est), fe, "bedlam",
             0.0, 200.0, dict(human_pixels=int(human.sum()), sequence=seq, scene=scene_name,
                                    frames=[f[:-4] for f in frames]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures"))
    a = ap.parse_args()
    make_gtaim(a.out)
    make_behave(a.out)
    make_bedlam(a.out)


if __name__ == "__main__":
    main()
