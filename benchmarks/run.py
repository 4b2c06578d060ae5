"""sculpt's benchmark: speed, quality and scale, beside what users would pick instead.

    python benchmarks/run.py --quick          # CI-sized: 2 pairs, 3 methods, 2 scales
    python benchmarks/run.py                  # everything; writes benchmarks/RESULTS.md
    python benchmarks/run.py --scale-only     # or --printable-only: one table, printed

Every method runs on the same pairs in the same process. See RESULTS.md for the tables.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from sculpt_cli.geometry import load_mesh, normalize_frame, surface_chamfer  # noqa: E402
from sculpt_cli.pipeline.blend import frame_metrics  # noqa: E402
from sculpt_cli.printable import make_printable, place_on_bed, self_intersections  # noqa: E402

EX = ROOT / "examples" / "meshes"
PAIRS = [
    ("airplane", "chair"), ("chair", "airplane"), ("vase", "mug"), ("mug", "vase"),
    ("torus_knot", "mug"), ("mug", "torus_knot"), ("airplane", "vase"), ("vase", "chair"),
    ("chair", "torus_knot"), ("torus_knot", "airplane"), ("vase_50k", "airplane"), ("airplane_1k", "mug"),
]
QUICK_PAIRS = [("airplane", "chair"), ("vase", "mug")]


def _mesh(name: str):
    if name.endswith("_50k") or name.endswith("_1k"):
        import manifold3d
        base, size = name.rsplit("_", 1)
        m = load_mesh(EX / f"{base}.obj").mesh
        man = manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.asarray(m.vertices, np.float32),
                                                  tri_verts=np.asarray(m.faces, np.uint32)))
        if size == "50k":
            man = man.refine(3)
        else:
            man = man.simplify(0.004 * float(np.ptp(m.vertices, axis=0).max()))
        out = man.to_mesh()
        return np.asarray(out.vert_properties[:, :3], np.float64), np.asarray(out.tri_verts, np.int64)
    m = load_mesh(Path(name) if Path(name).suffix else EX / f"{name}.obj").mesh
    return np.asarray(m.vertices), np.asarray(m.faces)


def _normalised(name, source: bool = True):
    """The mesh in the common frame, as ``sculpt blend`` fits it as a source (refined if
    low-poly, its long edges split); a target only refined if low-poly, as before the
    thirty-second session (blend samples a target's surface, whatever its triangles)."""
    from sculpt_cli.config import BlendConfig
    from sculpt_cli.pipeline.blend import refined_source

    v, f = _mesh(name)
    v, f, _ = refined_source(v, f, BlendConfig.min_source_faces, BlendConfig.long_edges if source else 0.0)
    return normalize_frame(v).to_normalized(v), f


#: Broad-phase candidates past which a frame's crossings are not counted (the search's default).
_COUNT_LIMIT = 50_000_000


def _crossing_pairs(vertices: np.ndarray, faces: np.ndarray) -> int:
    """Crossing face pairs of a frame; a frame too crumpled for the search to count (its
    broad phase over its limit: a collapsed flow of a swept setting) counts as one more than
    the limit, so a sweep goes on and the frame counts as crossing."""
    try:
        return int(len(self_intersections(vertices, faces, max_pairs=_COUNT_LIMIT)))
    except MemoryError:
        return _COUNT_LIMIT + 1


def evaluate(method: str, fn, sname: str, tname: str, steps: int, repair: bool) -> dict:
    sv, sf = _normalised(sname)
    tv, tf = _normalised(tname, source=False)
    t0 = time.perf_counter()
    frames, info = fn(sv, sf, tv, tf, steps)
    seconds = time.perf_counter() - t0
    ch = surface_chamfer(frames[-1], sf, tv, tf)
    m = frame_metrics(sv, frames, sf)
    si = [_crossing_pairs(f, sf) for f in frames]
    row = {
        "method": method, "pair": f"{sname} -> {tname}", "source_vertices": int(len(sv)),
        "seconds": round(seconds, 2), "chamfer": ch["chamfer"], "hausdorff95": ch["hausdorff95"],
        "edge_distortion": float(np.mean(m["edge_distortion"])), "max_flipped": m["max_flipped"],
        "max_area_10x": m["max_area_10x"], "max_flipped_mid": m["max_flipped_intermediate"],
        "max_area_10x_mid": m["max_area_10x_intermediate"], "self_intersections_max": max(si),
        "frames_self_intersecting": int(sum(1 for x in si if x)), "max_progress_lag": m["max_progress_lag"], **info,
    }
    if repair:
        t1 = time.perf_counter()
        ok = kept = 0
        offsets = []
        for f in frames:
            v_mm = place_on_bed(f, 100.0)
            v_out, f_out, rec = make_printable(v_mm, sf, min(50_000, max(2 * len(sf), 10_000)),
                                               thicken=0.5, thicken_cells=0.5, settle=True)
            ok += bool(rec.after.printable)
            kept += bool(np.array_equal(f_out, sf))
            if any(a.startswith("remeshed") for a in rec.actions):  # rebuilt (not kept or only decimated)
                offsets.append(_mean_offset(v_out, v_mm, sf))
        row["printable_after_repair"] = ok / len(frames)
        row["frames_keeping_source_faces"] = kept
        row["frames_rebuilt"] = len(offsets)
        row["rebuilt_offset_mm"] = round(float(np.mean(offsets)), 3) if offsets else "-"
        row["repair_seconds"] = round(time.perf_counter() - t1, 2)
    return row


def _mean_offset(points: np.ndarray, v: np.ndarray, f: np.ndarray) -> float:
    """Mean distance, mm, of a rebuilt frame's vertices ``points`` from the fitted frame's
    surface ``v``, ``f`` (both 100 mm parts): how far the rebuild's walls grew past it (0.5 mm is
    the wall asked, half of ``--min-wall``)."""
    from sculpt_cli.geometry.metrics import nearest_on_surface

    return float(np.mean(nearest_on_surface(points, v, f)[0]))


def noise_floor() -> float:
    tv, tf = _normalised("chair", source=False)
    return surface_chamfer(tv, tf, tv, tf, seed=11)["chamfer"]


def _peak_rss_mb() -> float:
    """This process's peak resident memory. VmHWM starts afresh at exec, unlike
    ``getrusage``'s ru_maxrss, which Linux carries over from the parent process."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return round(int(line.split()[1]) / 1024, 1)
    except OSError:
        pass
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def scale_child(vertices: int) -> dict:
    """Run in a fresh process: one blend of a ``vertices``-vertex sphere-like source."""
    import tempfile

    import trimesh

    from sculpt_cli import BlendConfig, FitConfig, blend

    sub = {1_000: 3, 10_000: 5, 50_000: 6, 160_000: 7}[vertices]
    s = trimesh.creation.icosphere(subdivisions=sub)
    s.vertices *= [1.0, 0.7, 0.5]
    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "src.stl"
        s.export(src)
        # the naive baseline's report on, as `sculpt blend` runs by default (until the
        # thirty-first session this table left it off, and with it the baseline's 8 s of
        # nearest-sample queries on the 163,842-vertex source)
        cfg = BlendConfig(fit=FitConfig(steps=8, iterations=200, patience=10_000))
        t0 = time.perf_counter()
        r = blend(src, EX / "chair.obj", Path(d) / "out", cfg)
        total = time.perf_counter() - t0
    far = r.report["fit"]["far_refit"]  # a 200-iteration fit ending over 0.01 is fitted again, 600
    ran = far["iterations_first"] + far["iterations_run"] if far else r.report["fit"]["iterations"]
    return {
        "source_vertices": int(len(s.vertices)),
        "iterations": ran,
        "far_refit": "kept" if far and far["kept"] else ("not kept" if far else "-"),
        "ms_per_iteration": round(1000 * r.report["fit"]["seconds"] / ran, 2),
        "fit_s": r.report["timings_s"]["fit"], "frames_s": r.report["timings_s"]["frames"],
        "export_s": r.report["timings_s"]["export"], "total_s": round(total, 2),
        "peak_rss_mb": _peak_rss_mb(),
    }


def printable_bench() -> list[dict]:
    """Speed of the printable stage: validating a clean ~100k-face frame, and repairing +
    simplifying broken ones (an overlapping-bodies soup and a folded frame)."""
    import trimesh

    from sculpt_cli.printable import check_solid

    rows = []
    s = trimesh.creation.icosphere(subdivisions=6)  # 81,920 faces
    for name, m in (("clean sphere 82k faces", s),):
        v = m.vertices * 50
        t = time.perf_counter()
        c = check_solid(v, m.faces)
        rows.append({"case": f"validate {name}", "faces": len(m.faces), "seconds": round(time.perf_counter() - t, 3),
                     "printable": c.printable})
    # clean frames of about 25k and 100k faces (manifold3d spheres)
    import manifold3d
    for segments in (224, 448):
        mesh = manifold3d.Manifold.sphere(50.0, segments).to_mesh()
        v, f = np.asarray(mesh.vert_properties[:, :3], float), np.asarray(mesh.tri_verts, int)
        t = time.perf_counter()
        c = check_solid(v, f)
        rows.append({"case": f"validate clean sphere {len(f) // 1000}k faces", "faces": len(f),
                     "seconds": round(time.perf_counter() - t, 3), "printable": c.printable})
    a = trimesh.creation.icosphere(subdivisions=6, radius=30)
    b = a.copy()
    b.apply_translation([25, 5, 3])
    soup = trimesh.util.concatenate([a, b])
    folded = s.vertices.copy() * 50
    top = folded[:, 2] > 15
    folded[top, 2] -= 80
    folded[top, 0] += 1.5
    plate = trimesh.creation.box((100, 100, 1.0)).subdivide().subdivide().subdivide()
    holed = (plate.vertices, plate.faces[3:])  # a 1 mm plate with a hole: thinner than the budget's cells
    for name, (v, f), kw in (("overlapping bodies 164k faces", (soup.vertices, soup.faces), {}),
                             ("folded frame 82k faces", (folded, s.faces), {}),
                             ("folded frame 82k faces, as blend repairs frames", (folded, s.faces),
                              {"thicken": 0.5, "thicken_cells": 0.5, "settle": True}),
                             ("100 x 100 x 1 mm plate with a hole", holed, {})):
        t = time.perf_counter()
        v2, f2, rec = make_printable(v, f, 50_000, **kw)
        rows.append({"case": f"repair + simplify {name}", "faces": len(f2),
                     "seconds": round(time.perf_counter() - t, 3), "printable": rec.after.printable})
    return rows


def scale_row(n: int) -> dict:
    """One scale measurement, in a fresh process so its peak memory is its own."""
    out = subprocess.run([sys.executable, __file__, "--scale-child", str(n)], capture_output=True,
                         text=True, check=True)
    row = json.loads(out.stdout.strip().splitlines()[-1])
    print(json.dumps(row), file=sys.stderr, flush=True)
    return row


def _pooled_offset(rows: list[dict]):
    """:func:`_mean_offset` over every rebuilt frame of ``rows`` (each row's mean weighted by
    its rebuilt frames), or ``"-"`` where none was rebuilt."""
    pairs = [(r["rebuilt_offset_mm"], r["frames_rebuilt"]) for r in rows if r.get("frames_rebuilt")]
    n = sum(k for _, k in pairs)
    return round(sum(x * k for x, k in pairs) / n, 3) if n else "-"


def _table(rows: list[dict], cols: list[str]) -> str:
    def fmt(x):
        if isinstance(x, float):
            return f"{x:.4f}" if abs(x) < 10 else f"{x:.1f}"
        return str(x)

    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="CI-sized run")
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--methods", default=None, help="comma-separated subset")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "RESULTS.md"))
    ap.add_argument("--json", default=None, help="also write the raw rows here")
    ap.add_argument("--scale-child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--scale-only", action="store_true", help="only the scale table (printed)")
    ap.add_argument("--printable-only", action="store_true", help="only the printable-stage table (printed)")
    args = ap.parse_args()
    if args.scale_child:
        print(json.dumps(scale_child(args.scale_child)))
        return 0
    if args.printable_only:
        rows = printable_bench()
        print(_table(rows, list(rows[0])))
        return 0
    if args.scale_only:
        rows = [scale_row(n) for n in ([1_000, 10_000] if args.quick else [1_000, 10_000, 50_000, 160_000])]
        print(_table(rows, list(rows[0])))
        return 0
    from methods import METHODS

    names = args.methods.split(",") if args.methods else (
        ["sculpt", "naive-nearest", "offsets-500"] if args.quick else list(METHODS))
    pairs = QUICK_PAIRS if args.quick else PAIRS
    rows = []
    for s, t in pairs:
        for name in names:
            if name == "nricp-amberg" and s.endswith("_50k"):
                continue  # trimesh's NRICP solves a dense-ish system per step; skipped above 10k vertices
            row = evaluate(name, METHODS[name], s, t, args.steps, repair=True)
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    scales = [1_000, 10_000] if args.quick else [1_000, 10_000, 50_000, 160_000]
    scale_rows = [scale_row(n) for n in scales]

    printable_rows = printable_bench()
    for r in printable_rows:
        print(json.dumps(r), file=sys.stderr, flush=True)

    import torch

    summary = []
    for name in names:
        rs = [r for r in rows if r["method"] == name]
        if not rs:
            continue
        summary.append({
            "method": name,
            "mean_seconds": float(np.mean([r["seconds"] for r in rs])),
            "mean_chamfer": float(np.mean([r["chamfer"] for r in rs])),
            "mean_hausdorff95": float(np.mean([r["hausdorff95"] for r in rs])),
            "mean_max_flipped": float(np.mean([r["max_flipped"] for r in rs])),
            "mean_max_area_10x": float(np.mean([r["max_area_10x"] for r in rs])),
            "mean_max_flipped_mid": float(np.mean([r["max_flipped_mid"] for r in rs])),
            "mean_max_area_10x_mid": float(np.mean([r["max_area_10x_mid"] for r in rs])),
            "frames_self_intersecting": int(sum(r["frames_self_intersecting"] for r in rs)),
            "printable_after_repair": float(np.mean([r["printable_after_repair"] for r in rs])),
            "frames_keeping_source_faces": int(sum(r["frames_keeping_source_faces"] for r in rs)),
            "rebuilt_offset_mm": _pooled_offset(rs),
            "mean_max_progress_lag": float(np.mean([r["max_progress_lag"] for r in rs])),
        })
    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    text = f"""# sculpt benchmark results

Generated by `python benchmarks/run.py{' --quick' if args.quick else ''}` on {dt.date.today().isoformat()}.
Machine: {os.cpu_count()} cores ({cpu}), Python {platform.python_version()}, torch {torch.__version__},
numpy {np.__version__}; CPU only. Frames per blend: {args.steps}.

Chamfer: symmetric surface Chamfer of the final frame (mean of the two one-way mean
nearest-surface distances, 10k samples each way against 200k reference samples), over the
target's bounding-box diagonal; Hausdorff-95 likewise. Estimator noise floor (the chair
against a second sampling of itself): {noise_floor():.4f}. Intermediate-frame metrics are the
worst frame: flipped = faces turned > 90 degrees since the previous frame, area 10x = faces
whose area share changed > 10x since the source (`_mid`: the worst of the intermediate
frames, leaving out the last, which must take the target's shape); edge distortion = mean |l/l0 - 1| over
frames. Self-intersections are counted before repair; "printable" is the fraction of frames
that pass `check` after sculpt's repair stage (100 mm parts, as `blend` repairs frames);
"keeping source faces" counts frames written with the source's own triangles (valid as they
were, or with a small fold smoothed or pushed apart in place) rather than rebuilt, and
"rebuilt offset" is how far the rebuilt frames' surfaces lie from the frames as fitted (mean
vertex distance, mm; the wall asked is 0.5 a side). Methods other than sculpt and
naive produce only a final shape; their frames are straight lines from the source to it.

## Summary (mean over pairs)

{_table(summary, list(summary[0]))}

## Per pair

{_table(rows, ["pair", "method", "source_vertices", "seconds", "chamfer", "hausdorff95", "edge_distortion",
               "max_flipped", "max_area_10x", "max_flipped_mid", "max_area_10x_mid", "self_intersections_max",
               "frames_self_intersecting", "printable_after_repair", "frames_keeping_source_faces",
               "rebuilt_offset_mm", "repair_seconds", "max_progress_lag"])}

## Printable stage (targets: validate a clean 100k-face frame <= 0.5 s; repair + simplify a broken one <= 5 s)

{_table(printable_rows, list(printable_rows[0]))}

## Scale (sphere-like source -> chair, 200 iterations, 8 frames, own process each)

{_table(scale_rows, list(scale_rows[0]))}
"""
    Path(args.out).write_text(text)
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "scale": scale_rows}, indent=2))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
