"""Fit settings side by side on the benchmark's 12 pairs: quality first, cost second.

    python benchmarks/sweep.py base= h32=hidden=32 fast=iterations=300,batch_points=384
    python benchmarks/sweep.py --pairs 4 base= small=hidden=48
    python benchmarks/sweep.py --only mug:torus_knot,chair:airplane base= fine=iterations=600
    python benchmarks/sweep.py --only ball:bowl,ball:mug,ball:vase,chair:bowl base= off=coverage_facing=0
    python benchmarks/sweep.py --only /path/a.stl:mug base=                # any mesh file by its path

Each argument is ``NAME=FIELD=VALUE,FIELD=VALUE`` (``NAME=`` for the defaults) of
:class:`~sculpt_cli.config.FitConfig`, or ``model=PATH`` and ``refine=K`` for a trained
checkpoint, zero-shot or fine-tuned (``warm=model=models/default.pt,refine=150``), and
``far_refit=K`` for blend's longer second fit of a pair ending over 0.01 (on by default, as
in ``blend``; ``far_refit=0`` compares single fits). Printed per setting: mean and worst final Chamfer,
worst intermediate flipped and area-10x fractions, frames that self-intersect before repair,
mean fit seconds. Fit seconds are only comparable within one run on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

# this checkout's package first (not an installed one), then the benchmark modules
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import methods  # noqa: E402
from run import PAIRS, evaluate  # noqa: E402


def _parse(spec: str) -> tuple[str, dict]:
    name, _, body = spec.partition("=")
    overrides = {}
    for item in filter(None, body.split(",")):
        key, _, raw = item.partition("=")
        value: object = raw
        for cast in (int, float):
            try:
                value = cast(raw)
                break
            except ValueError:
                continue
        if raw in ("true", "false"):
            value = raw == "true"
        overrides[key] = value
    return name, overrides


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("settings", nargs="+", help="NAME=FIELD=VALUE,... (NAME= for the defaults)")
    ap.add_argument("--pairs", type=int, default=len(PAIRS), help="first N benchmark pairs")
    ap.add_argument("--repair", action="store_true",
                    help="also repair every frame as blend does: frames keeping the source's triangles, seconds")
    ap.add_argument("--only", default="", help="these pairs instead, e.g. mug:torus_knot,airplane:chair")
    args = ap.parse_args()
    settings = [_parse(s) for s in args.settings]
    rows = {name: [] for name, _ in settings}
    pairs = [tuple(p.split(":")) for p in args.only.split(",")] if args.only else PAIRS[:args.pairs]
    for sname, tname in pairs:
        for name, overrides in settings:
            fn = lambda sv, sf, tv, tf, steps, o=overrides: methods.sculpt(sv, sf, tv, tf, steps, **o)  # noqa: E731
            row = evaluate(name, fn, sname, tname, 8, repair=args.repair)
            rows[name].append(row)
            kept = (f" kept {row['frames_keeping_source_faces']}/8 repair {row['repair_seconds']:.2f} s"
                    if args.repair else "")
            print(f"{name:>12} {row['pair']:<28} chamfer {row['chamfer']:.4f} flipped {row['max_flipped_mid']:.4f} "
                  f"area10x {row['max_area_10x_mid']:.4f} SI frames {row['frames_self_intersecting']} "
                  f"{row['seconds']:.1f} s lag {row['max_progress_lag']:.2f}{kept}"
                  + (" (refitted without coverage_facing)" if row.get("facing_fallback") else ""), flush=True)
    print("\n| setting | overrides | mean Chamfer | worst Chamfer | worst flipped (mid) | worst area-10x (mid) "
          "| SI frames | mean fit s |")
    print("|---|---|---|---|---|---|---|---|")
    for name, overrides in settings:
        r = rows[name]
        print(f"| {name} | {overrides or 'defaults'} | {np.mean([x['chamfer'] for x in r]):.4f} "
              f"| {max(x['chamfer'] for x in r):.4f} | {max(x['max_flipped_mid'] for x in r):.4f} "
              f"| {max(x['max_area_10x_mid'] for x in r):.4f} | {sum(x['frames_self_intersecting'] for x in r)} "
              f"| {np.mean([x['seconds'] for x in r]):.2f} | lag mean {np.mean([x['max_progress_lag'] for x in r]):.2f} "
              f"worst {max(x['max_progress_lag'] for x in r):.2f} |"
              + (f" kept {sum(x['frames_keeping_source_faces'] for x in r)}, repair "
                 f"{sum(x['repair_seconds'] for x in r):.1f} s" if args.repair else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
