#!/usr/bin/env python3
"""Frame-to-frame tracking, side by side: the built-in tracker against Open3D's point-to-plane ICP.

Both start at each clip's first ground-truth pose and follow it frame by frame on the same
observed points (the built-in depth segmenter's candidate pixels with depth, back-projected),
neither re-registering. `p2pt pipeline bench-track --export DIR` tracks the clips and writes the
exchange files; this script then runs Open3D on the same files, in the same run, and scores both
with one ADD-S (mean distance to the nearest ground-truth model point, the points the p2pt run
used: for each ground-truth model point the nearest predicted one) and one AUC (0-10 cm).

Open3D runs with one thread (OMP_NUM_THREADS=1) as the built-in tracker does; its time per frame
is the target's normal estimation plus the ICP. Variants, each the best practice of one use:
  * model->scene: the tool's surface points registered onto the observed cloud (normals
    estimated on the cloud, 30 nearest neighbours within 1 cm), the usual tracking set-up;
  * scene->model: the observed cloud registered onto the model (its exact normals), inverted.
Each at a maximum correspondence distance of 5 mm, 1 cm and 2 cm, 30 iterations at most.

Setup (not a test dependency): python3 -m venv VENV && VENV/bin/pip install open3d safetensors
numpy (matplotlib for the plot). Run from the repository:
  VENV/bin/python scripts/bench_track_open3d.py --clips H7 [--p2pt target/debug/p2pt] [--out DIR]
With no --clips it makes 40 clips (`p2pt sim human --clips 40 --seed 7`, the pipeline bench's).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

try:
    import open3d as o3d  # noqa: E402
    from safetensors.numpy import load_file, safe_open  # noqa: E402
except ImportError as e:  # pragma: no cover - a message, not a failure mode
    sys.exit(f"bench_track_open3d: {e}; install open3d, safetensors and numpy (see the script's docstring)")


def add_s(pred, gt, points):
    """ADD-S as engine::metrics::add_s (BOP adi): for each model point under the ground truth, the
    distance to the nearest model point under the prediction, averaged (m)."""
    p = points @ pred[:3, :3].T + pred[:3, 3]
    g = points @ gt[:3, :3].T + gt[:3, 3]
    d2 = ((g[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    return float(np.sqrt(d2.min(1)).mean())


def auc(errors, max_threshold=0.1):
    """ADD(-S) AUC as engine::metrics::auc: the step function integrated exactly, right ends."""
    e = np.sort(np.asarray(errors))
    n = len(e)
    area, previous, hits = 0.0, 0.0, 0
    for d in e:
        if d > max_threshold:
            break
        hits += 1
        area += (d - previous) * hits / n
        previous = d
    area += (max_threshold - previous) * hits / n
    return area / max_threshold


def cloud(points, normals=None):
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(normals.astype(np.float64))
    return pc


def track_open3d(ex, direction, max_distance):
    """Frame-to-frame ICP from the first ground-truth pose; poses and seconds per frame."""
    gt = ex["ground_truth"].astype(np.float64)
    offsets = ex["observed_offsets"]
    model = cloud(ex["model_points"], ex["model_normals"])
    estimation = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    criteria = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=30)
    pose = gt[0].copy()
    poses, seconds = [], []
    for i in range(len(gt)):
        observed = ex["observed"][offsets[i] : offsets[i + 1]]
        started = time.perf_counter()
        if len(observed) >= 10:
            scene = cloud(observed)
            if direction == "model->scene":
                scene.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.01, max_nn=30))
                result = o3d.pipelines.registration.registration_icp(
                    model, scene, max_distance, pose, estimation, criteria
                )
                pose = np.asarray(result.transformation)
            else:
                result = o3d.pipelines.registration.registration_icp(
                    scene, model, max_distance, np.linalg.inv(pose), estimation, criteria
                )
                pose = np.linalg.inv(np.asarray(result.transformation))
        seconds.append(time.perf_counter() - started)
        poses.append(pose.copy())
    return poses, seconds


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", type=Path, help="folder of RGB-D clips with ground truth")
    ap.add_argument("--p2pt", default=os.environ.get("P2PT", "p2pt"), help="the p2pt binary")
    ap.add_argument("--out", type=Path, help="where the exchange files, JSON and plot go")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="p2pt-track-open3d-"))
    out.mkdir(parents=True, exist_ok=True)
    clips = args.clips
    if clips is None:
        clips = out / "clips"
        subprocess.run([args.p2pt, "sim", "human", "--clips", "40", "--seed", "7", "-o", str(clips)], check=True)
    export = out / "exchange"
    started = time.perf_counter()
    ours = subprocess.run(
        [args.p2pt, "pipeline", "bench-track", "--clips", str(clips), "--export", str(export), "--json"],
        check=True,
        capture_output=True,
        text=True,
    )
    ours_wall = time.perf_counter() - started
    ours = json.loads(ours.stdout)

    variants = [(d, m) for d in ("model->scene", "scene->model") for m in (0.005, 0.01, 0.02)]
    errors = {"p2pt": []}
    seconds = {"p2pt": []}
    per_category = {}
    for v in variants:
        errors[v] = []
        seconds[v] = []
    for row in ours["clips"]:
        path = Path(row["export"])
        ex = load_file(str(path))
        with safe_open(str(path), framework="numpy") as f:
            category = f.metadata()["category"]
        points = ex["eval_points"].astype(np.float64)
        gt = ex["ground_truth"].astype(np.float64)
        mine = [add_s(p, g, points) for p, g in zip(ex["tracked"].astype(np.float64), gt)]
        # The same ADD-S as the p2pt run's (float32 exchange): a check that both are scored alike.
        worst = float(np.max(np.abs(np.asarray(mine) - ex["add_s_m"])))
        if worst > 1e-4:
            sys.exit(f"{path}: ADD-S here and in p2pt differ by {worst * 1e3:.3f} mm")
        errors["p2pt"] += mine
        seconds["p2pt"] += ex["step_s"].tolist()
        cat = per_category.setdefault(category, {"clips": 0, "p2pt": []})
        cat["clips"] += 1
        cat["p2pt"] += mine
        for v in variants:
            poses, secs = track_open3d(ex, *v)
            e = [add_s(p, g, points) for p, g in zip(poses, gt)]
            errors[v] += e
            seconds[v] += secs
            cat.setdefault(v, []).extend(e)
        print(f"{path.name}: p2pt {auc(mine):.3f}, Open3D " + ", ".join(
            f"{d} {m * 100:g} cm {auc(cat[(d, m)][-len(mine):]):.3f}" for d, m in variants
        ), file=sys.stderr)

    def name(v):
        return "p2pt (built in)" if v == "p2pt" else f"Open3D {v[0]}, {v[1] * 100:g} cm"

    summary = []
    for v in ["p2pt"] + variants:
        summary.append(
            {
                "tracker": name(v),
                "frames": len(errors[v]),
                "add_s_auc": auc(errors[v]),
                "median_add_s_mm": 1e3 * float(np.median(errors[v])),
                "within_1cm": float(np.mean(np.asarray(errors[v]) <= 0.01)),
                "ms_per_frame": 1e3 * float(np.mean(seconds[v])),
            }
        )
    best_index = max(range(len(variants)), key=lambda i: summary[1 + i]["add_s_auc"])
    best, best_key = summary[1 + best_index], variants[best_index]
    report = {
        "clips": len(ours["clips"]),
        "frames": len(errors["p2pt"]),
        "trackers": summary,
        "best_open3d": best["tracker"],
        "auc_ratio_p2pt_over_best_open3d": summary[0]["add_s_auc"] / max(best["add_s_auc"], 1e-12),
        "speed_ratio_p2pt_over_best_open3d": best["ms_per_frame"] / summary[0]["ms_per_frame"],
        "per_category": {
            c: {"clips": d["clips"], "p2pt": auc(d["p2pt"]), "best_open3d": auc(d[best_key])}
            for c, d in sorted(per_category.items())
        },
        "p2pt_wall_s": ours_wall,
        "open3d": o3d.__version__,
        "omp_threads": os.environ["OMP_NUM_THREADS"],
    }
    (out / "bench_track_open3d.json").write_text(json.dumps(report, indent=2))
    # Every frame's ADD-S (m) and time (s) per tracker, for other plots.
    np.savez(
        out / "bench_track_open3d_frames.npz",
        **{f"{name(v)} add_s_m": np.asarray(errors[v]) for v in ["p2pt"] + variants},
        **{f"{name(v)} seconds": np.asarray(seconds[v]) for v in ["p2pt"] + variants},
    )
    print(f"{report['clips']} clips, {report['frames']} frames, each tracker from the first frame's ground truth")
    print(f"{'tracker':<34} {'ADD-S AUC':>9} {'median mm':>9} {'<=1 cm':>7} {'ms/frame':>9}")
    for r in summary:
        print(
            f"{r['tracker']:<34} {r['add_s_auc']:>9.3f} {r['median_add_s_mm']:>9.1f} "
            f"{r['within_1cm']:>7.3f} {r['ms_per_frame']:>9.2f}"
        )
    print(f"\nper category (p2pt / {best['tracker']}):")
    for c, d in report["per_category"].items():
        print(f"  {c:<12} {d['clips']:>2} clips  {d['p2pt']:.3f} / {d['best_open3d']:.3f}")
    print(f"\nwritten {out / 'bench_track_open3d.json'}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        thresholds = np.linspace(0, 0.1, 201)
        for v in ["p2pt"] + variants:
            e = np.asarray(errors[v])
            ax.plot(thresholds * 100, [(e <= t).mean() for t in thresholds], label=name(v),
                    lw=2.5 if v == "p2pt" else 1)
        ax.set_xlabel("ADD-S threshold (cm)")
        ax.set_ylabel("fraction of frames")
        ax.set_title(f"Tracking from the ground truth, {report['frames']} frames")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "bench_track_open3d.png", dpi=120)
        print(f"plotted {out / 'bench_track_open3d.png'}")
    except ImportError:
        print("(no matplotlib: no plot)")


if __name__ == "__main__":
    main()
