"""Numbers for models/README.md: zero-shot vs per-pair fit vs warm start, on held-out pairs.

    python benchmarks/model_card.py models/default.pt [--pairs 6]

Held-out pairs are the checkpoint's own validation pairs (shapes never trained on), read
from the data folder recorded in the checkpoint (regenerate it with the training command).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sculpt_cli.config import BlendConfig, FitConfig  # noqa: E402
from sculpt_cli.geometry import load_mesh, normalize_frame, surface_chamfer  # noqa: E402
from sculpt_cli.model.checkpoint import load_checkpoint  # noqa: E402
from sculpt_cli.pipeline.blend import learned_frames  # noqa: E402
from sculpt_cli.pipeline.naive import naive_frames, naive_pairing  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--refine", default="25,50,100,200")
    args = ap.parse_args()
    ck = load_checkpoint(args.checkpoint)
    folder = Path(ck["data"]["folder"])
    files = ck["data"]["files"]
    steps = ck["config"]["fit"]["steps"]
    ladder = [int(x) for x in args.refine.split(",")]
    rows = []
    for i, j in ck["data"]["val_pairs"][: args.pairs]:
        s, t = (load_mesh(folder / files[k]).mesh for k in (i, j))
        sv = normalize_frame(s.vertices).to_normalized(s.vertices)
        tv = normalize_frame(t.vertices).to_normalized(t.vertices)
        sf, tf = np.asarray(s.faces), np.asarray(t.faces)

        def score(cfg):
            t0 = time.perf_counter()
            frames, fit, _ = learned_frames(sv, sf, tv, tf, cfg)
            secs = time.perf_counter() - t0
            return surface_chamfer(frames[-1], sf, tv, tf)["chamfer"], secs

        zero, zero_s = score(BlendConfig(fit=FitConfig(steps=steps), model=args.checkpoint))
        cold, cold_s = score(BlendConfig(fit=FitConfig(steps=steps)))
        naive = surface_chamfer(naive_frames(sv, naive_pairing(sv, tv, tf), steps)[-1], sf, tv, tf)["chamfer"]
        warm = {}
        for k in ladder:
            warm[k] = score(BlendConfig(fit=FitConfig(steps=steps), model=args.checkpoint, refine=k))[0]
        reach = next((k for k in ladder if warm[k] <= cold), None)
        row = {"pair": f"{files[i]} -> {files[j]}", "source_vertices": len(sv), "naive": naive,
               "zero_shot": zero, "zero_shot_s": round(zero_s, 3), "cold_400": cold, "cold_s": round(cold_s, 2),
               **{f"warm_{k}": warm[k] for k in ladder}, "warm_iterations_to_cold": reach}
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    cols = list(rows[0])
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(f"{r[c]:.4f}" if isinstance(r[c], float) else str(r[c]) for c in cols) + " |")
    zs = np.mean([r["zero_shot"] for r in rows])
    cs = np.mean([r["cold_400"] for r in rows])
    print(f"\nmean zero-shot {zs:.4f}, mean cold-start fit {cs:.4f} (ratio {zs / cs:.2f}); "
          f"mean naive {np.mean([r['naive'] for r in rows]):.4f}")
    for k in ladder:
        print(f"mean warm start, {k} iterations: {np.mean([r[f'warm_{k}'] for r in rows]):.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
