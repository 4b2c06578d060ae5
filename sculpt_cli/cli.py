"""The ``sculpt`` command: a thin typer layer over :mod:`sculpt_cli`'s Python API.

Results (paths written, or one JSON document with ``--json``) go to stdout; progress and
errors go to stderr. Exit codes: 0 success, 1 a check failed, 2 usage error, 3 unreadable or
unusable input / unwritable output, 130 interrupted.
"""

from __future__ import annotations

import json
import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from . import __version__
from .config import BlendConfig, ExportConfig, FitConfig, train_fit_defaults
from .errors import InputError, UsageError, user_error

#: ``sculpt train``'s defaults for the fit settings it exposes (the same as ``TrainConfig``'s).
_TRAIN = train_fit_defaults()

app = typer.Typer(
    name="sculpt",
    help="Printable in-between sculptures from two meshes, by learned interpolation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # click's plain help: at 80 columns rich's boxed tables cut long option names short
    # ("--neighbourhood-…") and wrapped help text a word a line; plain help fits any width and pipes
    rich_markup_mode=None,
)
err = Console(stderr=True)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"sculpt {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """sculpt: printable in-between sculptures from two meshes."""


def _model_steps(path: Path) -> int:
    from .model.checkpoint import load_checkpoint

    return int(load_checkpoint(path)["config"]["fit"]["steps"])


@contextmanager
def _reported(debug: bool):
    """The CLI boundary: any error inside becomes one red line and its exit code.

    trimesh's own warnings (logged for library users: "failed to process extension ...") and
    Python warnings from the libraries (numpy's "invalid value encountered in cast" on a damaged
    file) stay out of the output unless ``--debug``; what matters of them sculpt reports itself."""
    import logging
    import warnings

    logging.getLogger("trimesh").setLevel(logging.WARNING if debug else logging.ERROR)
    with warnings.catch_warnings():
        if not debug:
            warnings.simplefilter("ignore")
        try:
            yield
        except (typer.Exit, typer.Abort):
            raise
        except (KeyboardInterrupt, Exception) as exc:  # noqa: BLE001 - CLI boundary
            _fail(exc, debug)


def _say(colour: str, label: str, text: str) -> None:
    """One line on stderr: a coloured label, then ``text`` as it is. File names and messages are
    escaped, so brackets in them (``scan [v2].stl``) are printed, not read as rich markup."""
    err.print(f"[{colour}]{label}:[/{colour}] {escape(text)}", highlight=False, soft_wrap=True)


def _fail(exc: BaseException, debug: bool) -> None:
    if debug:
        err.print_exception()
    if isinstance(exc, KeyboardInterrupt):
        err.print("[red]interrupted[/red]")
        raise typer.Exit(130)
    known = user_error(exc)
    if known is not None:
        _say("red", "error", str(known))
        raise typer.Exit(known.exit_code)
    _say("red", "internal error", f"{type(exc).__name__}: {exc} (rerun with --debug and report it)")
    raise typer.Exit(1)


@app.command(
    short_help="Blend SOURCE into TARGET: one printable mesh per learned step.",
    epilog=(
        "Examples:\n\n\b\n"
        "  sculpt blend examples/meshes/airplane.obj examples/meshes/chair.obj \\\n"
        "      --steps 8 --out blends/\n\n\b\n"
        "  sculpt blend a.stl b.obj --size 150 --format obj --seed 3 \\\n"
        "      --out run3/ --force"
    )
)
def blend(
    source: Path = typer.Argument(..., metavar="SOURCE",
                                  help="Mesh whose faces every frame reuses (- reads it from stdin)."),
    target: Path = typer.Argument(..., metavar="TARGET",
                                  help="Mesh the last frame should match (- reads it from stdin)."),
    out: Path = typer.Option(Path("blends"), "--out", "-o", help="Output folder."),
    steps: Optional[int] = typer.Option(None, "--steps", "-n",
                                        help="Learned steps = frames written; 8, or the model's T, by default."),
    iterations: int = typer.Option(
        FitConfig.iterations,
        help="Most fitting iterations of a fit (one ending far from the target gets a longer second fit: "
             "--far-refit)."),
    model: Optional[Path] = typer.Option(None, "--model", help="Checkpoint from `sculpt train`: blend zero-shot."),
    refine: int = typer.Option(0, "--refine", help="With --model: fine-tune this many iterations on the pair."),
    neighbourhood_weight: float = typer.Option(
        FitConfig.neighbourhood_weight, "--neighbourhood-weight",
        help="Weight of the term keeping source neighbours at their distances: higher = fewer folds, looser fit."),
    fold_weight: float = typer.Option(
        FitConfig.fold_weight, "--fold-weight",
        help="Weight of the term against faces turning over between steps (0 = the paper's loss only)."),
    area_weight: float = typer.Option(
        FitConfig.area_weight, "--area-weight",
        help="Weight of the term against faces growing or shrinking over 4x (0 = off)."),
    pace_weight: float = typer.Option(
        FitConfig.pace_weight, "--pace-weight",
        help="Weight of the term spacing the frames evenly along the way (0 = the fit's own pace)."),
    coverage_facing: float = typer.Option(
        FitConfig.coverage_facing, "--coverage-facing",
        help="How much a target point's match must face its way where its nearest point faces away "
             "(lets a solid hollow out into a cup or bowl, or cover both sides of an open sheet; a fit it "
             "pulls apart goes on without it; 0 = plain nearest points)."),
    refit_volume_weight: float = typer.Option(
        BlendConfig.refit_volume_weight, "--refit-volume-weight",
        help="A fit whose last frame encloses under a tenth of the target's volume (it covers the target in "
             "layers, partly inside out) is fitted again with a term keeping each frame's volume, at this "
             "weight; 0 = no second fit."),
    far_refit: int = typer.Option(
        BlendConfig.far_refit, "--far-refit", min=0,
        help="A fit whose last frame ends over 0.01 (Chamfer over the target's diagonal) from the target is "
             "fitted again with this many times --iterations, and the closer kept; 0 = no second fit."),
    fold_retries: int = typer.Option(
        BlendConfig.fold_retries, "--fold-retries", min=0,
        help="Where a middle frame folds (1 % of its faces turned over or 10x in area), fit again with up to "
             "this many further seeds and keep the least folded; 0 = never."),
    seed: int = typer.Option(0, help="Random seed; the same seed gives the same files."),
    tries: int = typer.Option(
        BlendConfig.tries, "--tries",
        help="Fit this many times (seeds --seed, --seed + 1, ...) and keep the fit closest to the target; "
             "each try costs one fit."),
    device: str = typer.Option("cpu", help="Torch device: cpu, cuda, cuda:N or auto."),
    threads: int = typer.Option(
        FitConfig.threads, "--threads", min=0,
        help="CPU threads for the fit (0: OMP_NUM_THREADS if set, else 1). More rarely pays on "
             "small fits and slows them badly when other work shares the cores."),
    size: float = typer.Option(ExportConfig.size_mm, "--size", help="Longest extent of each part in mm."),
    same_scale: bool = typer.Option(
        False, "--same-scale",
        help="One scale for all frames (the largest gets --size), so they keep their relative sizes."),
    faces: int = typer.Option(ExportConfig.faces, "--faces", help="Simplify frames above this many triangles."),
    min_wall: float = typer.Option(ExportConfig.min_wall_mm, "--min-wall",
                                   help="Rebuilt (folded) frames are thickened so folds print this thick, mm."),
    fmt: str = typer.Option("stl", "--format", help="stl, obj, ply or 3mf."),
    max_faces: int = typer.Option(BlendConfig.max_faces, help="Refuse inputs with more triangles."),
    min_source_faces: int = typer.Option(
        BlendConfig.min_source_faces, "--min-source-faces",
        help="Refine sources with fewer triangles to about this many first (0 = never)."),
    long_edges: float = typer.Option(
        BlendConfig.long_edges, "--long-edges",
        help="Split a source's edges longer than this many times an even --min-source-faces mesh's "
             "first, where such triangles hold 45% of its area or more (0 = never)."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON on stdout."),
    preview: bool = typer.Option(False, "--preview", help="Also write OUT/sheet.png of the frames."),
    baseline: bool = typer.Option(True, "--baseline/--no-baseline",
                                  help="Also measure naive interpolation for the report (about 1 s)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress on stderr."),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks."),
) -> None:
    """Blend SOURCE into TARGET: write one printable mesh per learned step, plus blend.json.
    Exit 1 if a frame it wrote is not a printable solid (named on stderr)."""
    from .pipeline.blend import blend as run_blend

    show = not quiet and err.is_terminal
    with _reported(debug):
        if steps is None:
            steps = 8
            if model is not None:
                steps = _model_steps(model)
        config = BlendConfig(
            fit=FitConfig(steps=steps, iterations=iterations, seed=seed, device=device, threads=threads,
                          neighbourhood_weight=neighbourhood_weight, fold_weight=fold_weight,
                          area_weight=area_weight, pace_weight=pace_weight, coverage_facing=coverage_facing),
            export=ExportConfig(size_mm=size, faces=faces, format=fmt, force=force, min_wall_mm=min_wall,
                                same_scale=same_scale),
            max_faces=max_faces, model=str(model) if model else None, refine=refine, baseline=baseline,
            min_source_faces=min_source_faces, long_edges=long_edges, tries=tries, refit_volume_weight=refit_volume_weight,
            far_refit=far_refit, fold_retries=fold_retries,
        )
        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                      TimeElapsedColumn(), console=err, disable=not show, transient=False) as bar:
            tasks: dict[str, int] = {}
            shown: dict[str, int] = {}  # each stage's last position

            def on_progress(stage: str, done: int, total: int, info: dict) -> None:
                if stage not in tasks:
                    tasks[stage] = bar.add_task(stage, total=max(total, 1), info="")
                text = f"loss {info['loss']:.5f}" if "loss" in info else ""
                shown[stage] = done
                bar.update(tasks[stage], completed=done, total=max(total, 1), info=text)

            result = run_blend(source, target, out, config, progress=on_progress)
            if preview:
                from .pipeline.preview import preview_files

                result.files.append(preview_files(result.files, out / "sheet.png", force=True)[0])
            if "fit" in tasks:  # an early stop: the bar as finished where it stopped (over every fit it ran)
                bar.update(tasks["fit"], total=shown["fit"] or 1, completed=shown["fit"] or 1)
    if as_json:
        typer.echo(json.dumps(result.report, indent=2))
    else:
        for path in result.files:
            typer.echo(str(path))
    if show:
        m = result.report["metrics"]
        lc = m["learned"]["final_chamfer"]["chamfer"]
        msg = f"final Chamfer {lc:.4f} (learned)"
        if m["naive"]:
            msg += f" vs {m['naive']['final_chamfer']['chamfer']:.4f} (naive)"
        msg += (f"; max flipped faces {m['learned']['max_flipped']:.2%}"
                + (f" vs {m['naive']['max_flipped']:.2%}" if m["naive"] else ""))
        err.print(msg + f"; {result.report['timings_s']['total']:.1f} s", highlight=False)
        for note in result.report["notes"]:
            _say("yellow", "note", note)
    bad = result.unprintable
    if bad:
        _say("yellow", "warning", f"{len(bad)} frame(s) are not printable solids: {', '.join(bad)}")
        raise typer.Exit(1)  # written, but a check failed: scripts that go on to slice must know


@app.command(
    short_help="Printability report per file (exit 1 if one is not printable).",
    epilog=(
        "Examples:\n\n\b\n"
        "  sculpt check blends/*.stl\n\n\b\n"
        "  sculpt check part.obj --json | jq .[0].thinnest_wall_mm"
    )
)
def check(
    files: list[Path] = typer.Argument(..., metavar="FILES",
                                       help="Mesh files or folders of them to check (units taken as mm; - reads "
                                            "one from stdin)."),
    as_json: bool = typer.Option(False, "--json", help="Print the reports as one JSON list."),
    max_faces: int = typer.Option(BlendConfig.max_faces, help="Refuse inputs with more triangles."),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks."),
) -> None:
    """Printability report per file. Exit 0 only if every file is printable, 1 if one is not,
    3 if one cannot be read (the others are still checked and reported)."""
    from .geometry.io import mesh_files
    from .pipeline.solidify import check_file

    reports, unreadable = [], []
    with _reported(debug):
        if sum(str(f) == "-" for f in files) > 1:
            raise UsageError("standard input (-) can be checked only once")
        todo = []  # (file, the error found listing it): a folder stands for its mesh files
        for f in files:
            try:
                todo += [(g, None) for g in mesh_files([f])]
            except InputError as exc:
                todo.append((f, exc))
        for f, problem in todo:
            try:
                if problem is not None:
                    raise problem
                reports.append(check_file(f, max_faces=max_faces))
            except Exception as exc:  # noqa: BLE001 - one unreadable file must not hide the others' reports
                known = user_error(exc)
                if known is None or len(todo) == 1:
                    raise
                _say("red", "error", str(known))
                unreadable.append(known)
                reports.append({"file": str(f), "printable": False, "error": str(known)})
    if as_json:
        typer.echo(json.dumps(reports, indent=2))
    else:
        columns = ("file", "printable", "watertight", "status", "self-int.", "bodies", "genus",
                   "volume mm3", "bbox mm", "thinnest wall mm", "notes")
        rows = [(r["file"], "no", *["-"] * (len(columns) - 3), r["error"]) if "error" in r else
                (r["file"], "yes" if r["printable"] else "no", str(r["watertight"]), r["manifold_status"],
                 str(r["self_intersections"]), str(r["bodies"]), str(r["genus"]), _mm(r["volume_mm3"]),
                 " x ".join(_mm(x) for x in r["bbox_mm"]), str(r["thinnest_wall_mm"]), "; ".join(r["notes"]) or "-")
                for r in reports]
        out = Console()
        if not out.is_terminal:  # a pipe or a file: one tab-separated line per file, whole
            typer.echo("\t".join(columns))
            for row in rows:  # a tab or line break inside a field (a file name) would split it
                typer.echo("\t".join(x.replace("\\", "\\\\").replace("\t", "\\t").replace("\n", "\\n")
                                     .replace("\r", "\\r") for x in row))
        else:
            _check_table(out, reports)
    if unreadable:
        raise typer.Exit(max(e.exit_code for e in unreadable))
    if not all(r["printable"] for r in reports):
        raise typer.Exit(1)


def _check_table(out: Console, reports: list[dict]) -> None:
    """``sculpt check`` on a terminal: a table where it fits (100 columns or more), else one
    block per file; each file's notes as whole lines after it (in a table cell they were a
    column of word stubs). Unreadable files are left out of the notes: their error is on stderr."""
    import textwrap

    from rich.table import Table
    from rich.text import Text

    def indented(text: str) -> None:  # wrapped lines keep the indent
        for line in textwrap.wrap(text, max(out.width - 1, 20), initial_indent="  ", subsequent_indent="  "):
            out.print(line, highlight=False, markup=False, soft_wrap=True)

    def cells(r: dict) -> list[str]:
        wall = r["thinnest_wall_mm"]
        crossings = r["self_intersections"]  # None: too many overlapping triangles to count
        return ["yes" if r["watertight"] else "no", "-" if crossings is None else str(crossings), str(r["bodies"]),
                "-" if r["genus"] is None else str(r["genus"]), _mm(r["volume_mm3"]),
                " x ".join(_mm(x) for x in r["bbox_mm"]), "-" if wall is None else _mm(wall)]

    def verdict(r: dict) -> Text:
        return Text("yes", style="green") if r["printable"] else Text("no", style="red")

    if out.width >= 100:
        table = Table(title="sculpt check")
        table.add_column("file", overflow="fold", min_width=12, ratio=1)  # folds rather than being cut
        for col in ("printable", "closed", "crossings", "bodies", "genus", "volume mm3", "size mm", "wall mm"):
            table.add_column(col, no_wrap=col == "size mm")
        for r in reports:
            table.add_row(Text(r["file"]), verdict(r), *(["-"] * 7 if "error" in r else cells(r)))
        out.print(table)
    for r in reports:
        if out.width < 100:
            line = Text(r["file"], style="bold")
            line.append("  printable: ").append(verdict(r))
            out.print(line, highlight=False)
            if "error" not in r:
                _, _, _, genus, volume, size, wall = cells(r)
                n, x = r["bodies"], r["self_intersections"]
                shape = ["closed" if r["watertight"] else "open", f"{n} {'body' if n == 1 else 'bodies'}"]
                shape += [] if genus == "-" else [f"genus {genus}"]
                shape += ["crossings not counted" if x is None else
                          f"{x} crossing pair{'' if x == 1 else 's'}" if x else "no crossings"]
                sizes = [f"{volume} mm3", f"{size} mm"] + ([] if wall == "-" else [f"thinnest wall {wall} mm"])
                indented(f"{', '.join(shape)}; {'; '.join(sizes)}")
        for note in [] if "error" in r else r["notes"]:
            if out.width < 100:
                indented(note)
            else:
                out.print(Text(f"{r['file']}: ", style="bold").append(note), highlight=False)


def _mm(x: float) -> str:
    """A length or volume for the table: one decimal, or significant figures when tiny or
    huge (a part in metres read as millimetres is 1e9 mm3 a cubic metre, not 10 digits)."""
    return f"{x:.1f}" if 1 <= abs(x) < 1e9 or x == 0 else f"{x:.3g}"


@app.command(
    short_help="Turn any mesh into a printable solid.",
    epilog=(
        "Examples:\n\n\b\n"
        "  sculpt repair scan.stl --out scan_fixed.stl\n\n\b\n"
        "  sculpt repair model.obj --out model.3mf --faces 20000 --size 80\n\n\b\n"
        "  sculpt repair leaf.stl --out leaf_2mm.stl --min-wall 2"
    )
)
def repair(
    source: Path = typer.Argument(..., metavar="SOURCE", help="Any mesh file (- reads it from stdin)."),
    out: str = typer.Option(..., "--out", "-o",
                            help="Output file (.stl, .obj, .ply, .3mf), a folder (existing, or ending in /) "
                                 "to write <input name>.stl into, or - for stdout."),
    fmt: str = typer.Option("", "--format", help="stl, obj, ply or 3mf (default: OUT's extension; stl for a "
                                                 "folder or -)."),
    faces: int = typer.Option(ExportConfig.faces, "--faces", help="Triangle budget."),
    size: float = typer.Option(ExportConfig.size_mm, "--size", help="Longest extent in mm; 0 keeps the units."),
    min_wall: float = typer.Option(
        0.0, "--min-wall",
        help="A mesh that must be rebuilt is thickened so sheets and open surfaces print as walls this thick, mm "
             "(0: not thickened; a flat sheet is then refused)."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing output."),
    as_json: bool = typer.Option(False, "--json", help="Print what was done as JSON."),
    max_faces: int = typer.Option(BlendConfig.max_faces, help="Refuse inputs with more triangles."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress on stderr."),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks."),
) -> None:
    """Turn any mesh into a printable solid: clean, rebuild if needed, simplify, scale."""
    from contextlib import nullcontext

    from .pipeline.solidify import repair_file

    show = not quiet and err.is_terminal  # a rebuild of a large scan takes tens of seconds
    to_stdout = out == "-"
    with _reported(debug):
        if to_stdout and as_json:
            raise UsageError("--out - writes the mesh to stdout, so --json cannot go there too")
        if to_stdout and sys.stdout.isatty():
            raise UsageError("--out - writes binary mesh data to stdout: redirect it to a file or a pipe")
    with _reported(debug), (err.status(f"repairing {escape(source.name)}") if show else nullcontext()):
        result = repair_file(source, sys.stdout.buffer if to_stdout else out, faces=faces, size_mm=size or None,
                             fmt=fmt or None, force=force, max_faces=max_faces, min_wall_mm=min_wall)
    if not to_stdout:
        typer.echo(json.dumps(result, indent=2) if as_json else result["output"])
    if show:  # what was done, for the person watching: "remeshed; dropped 1 speck body ...; 48,554 faces"
        actions = [a.split(" (")[0] for a in result["repair"]["actions"]]
        done = "; ".join(actions) or "already a printable solid: its surface kept as is"
        if not any(a.startswith("simplified") for a in actions):  # that one names the count itself
            done += f"; {result['faces']:,} faces"
        if result["faces"] > faces:
            done += f" (over the {faces:,}-face budget: simplifying further broke the solid)"
        err.print(escape(done), highlight=False, soft_wrap=True)


@app.command(
    short_help="Render frames side by side as a PNG (or GIF).",
    epilog=(
        "Examples:\n\n\b\n"
        "  sculpt preview blends/ --out blends/sheet.png\n\n\b\n"
        "  sculpt preview blends/frame_*.stl --out sheet.png --gif blend.gif"
    )
)
def preview(
    inputs: list[Path] = typer.Argument(..., metavar="INPUTS", help="A blend folder, or mesh files."),
    out: Path = typer.Option(Path("sheet.png"), "--out", "-o", help="Contact sheet PNG."),
    gif: Optional[Path] = typer.Option(None, "--gif", help="Also write a frame-by-frame GIF."),
    columns: int = typer.Option(4, help="Panels per row."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing pictures."),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks."),
) -> None:
    """Render frames side by side (headless: no display or GPU needed)."""
    from .pipeline.preview import preview_files

    with _reported(debug):
        written = preview_files(inputs, out, gif=gif, columns=columns, force=force)
    for p in written:
        typer.echo(str(p))


@app.command(
    short_help="Blend many pairs for a print run.",
    epilog=(
        "Examples:\n\n\b\n"
        "  sculpt batch pairs.csv --out prints/ --workers 2\n\n\b\n"
        "  sculpt batch examples/meshes --all-pairs --out all/ --steps 4\n\n\b\n"
        "  cat pairs.jsonl | sculpt batch - --out prints/ --resume --json"
    )
)
def batch(
    pairs: str = typer.Argument(..., metavar="PAIRS",
                                help="CSV or JSON Lines of source,target[,steps,size,faces,seed,name,format]; "
                                     "'-' reads stdin; a folder with --all-pairs."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder; one sub-folder per row."),
    all_pairs_: bool = typer.Option(False, "--all-pairs", help="PAIRS is a folder: blend every ordered pair."),
    workers: int = typer.Option(0, "--workers", "-j", help="Parallel processes (0: one per core, at most 8; each then uses one torch thread)."),
    resume: bool = typer.Option(False, "--resume", help="Skip rows whose outputs and report are complete."),
    dask: Optional[str] = typer.Option(None, "--dask", help="Run rows on this Dask scheduler address instead."),
    steps: int = typer.Option(8, "--steps", "-n", help="Default steps per blend."),
    iterations: int = typer.Option(FitConfig.iterations, help="Most fitting iterations per fit (see --far-refit)."),
    seed: int = typer.Option(0, help="Default seed."),
    tries: int = typer.Option(BlendConfig.tries, "--tries",
                              help="Fits per blend (seeds seed, seed + 1, ...); each keeps its closest."),
    far_refit: int = typer.Option(BlendConfig.far_refit, "--far-refit", min=0,
                                  help="A blend ending over 0.01 from its target is fitted again with this many "
                                       "times --iterations, the closer kept; 0 = never."),
    fold_retries: int = typer.Option(BlendConfig.fold_retries, "--fold-retries", min=0,
                                     help="A blend whose middle frames fold is fitted again with up to this many "
                                          "further seeds, the least folded kept; 0 = never."),
    device: str = typer.Option("cpu", help="Torch device."),
    size: float = typer.Option(ExportConfig.size_mm, "--size", help="Default longest extent in mm."),
    same_scale: bool = typer.Option(False, "--same-scale",
                                    help="One scale for each blend's frames (its largest gets the size)."),
    faces: int = typer.Option(ExportConfig.faces, "--faces", help="Default triangle budget."),
    fmt: str = typer.Option("stl", "--format", help="Default format: stl, obj, ply or 3mf."),
    baseline: bool = typer.Option(False, "--baseline/--no-baseline",
                                  help="Also measure naive interpolation in every blend.json."),
    as_json: bool = typer.Option(False, "--json", help="Print batch.json on stdout."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress on stderr."),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks."),
) -> None:
    """Blend many pairs for a print run. Exit 1 if any row failed or wrote a frame that is not a printable
    solid."""
    from rich.table import Table
    from rich.text import Text

    from .pipeline.batch import all_pairs, decode_table, read_pairs, run_batch

    show = not quiet and err.is_terminal
    with _reported(debug):
        if all_pairs_:
            folder = Path(pairs)
            if not folder.is_dir():
                raise UsageError(f"{pairs}: --all-pairs needs a folder of meshes")
            rows = all_pairs(folder)
        elif pairs == "-":
            if sys.stdin.isatty():  # nothing piped in: reading would wait for typing
                raise InputError("<stdin>: is a terminal, not a pairs table; pipe one in (cat pairs.csv | sculpt batch -)")
            rows = read_pairs(decode_table(sys.stdin.buffer.read()), "<stdin>", Path.cwd())
        else:
            p = Path(pairs)
            if not p.is_file():
                raise InputError(f"{p}: no such pairs file" if not p.exists() else f"{p}: not a file")
            rows = read_pairs(decode_table(p.read_bytes()), str(p), p.parent)
        defaults = BlendConfig(
            fit=FitConfig(steps=steps, iterations=iterations, seed=seed, device=device),
            export=ExportConfig(size_mm=size, faces=faces, format=fmt, same_scale=same_scale), baseline=baseline,
            tries=tries, far_refit=far_refit, fold_retries=fold_retries,
        )
        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TimeElapsedColumn(), console=err, disable=not show) as bar:
            task = bar.add_task("batch", total=len(rows))

            def on_row(res: dict) -> None:
                bar.advance(task)
                if res["status"] == "failed":
                    _say("red", "failed", f"{res['name']}: {res['error']}")

            report = run_batch(rows, out, defaults, workers=workers or None, resume=resume,
                               dask_address=dask, on_row=on_row)
    if as_json:
        typer.echo(json.dumps(report, indent=2))
    else:
        for r in report["rows"]:
            for f in r.get("files", []):
                typer.echo(f)
    if not quiet:
        table = Table(title=f"sculpt batch: {report['counts']['ok']} ok, {report['counts']['failed']} failed, "
                            f"{report['counts']['skipped']} skipped")
        for col in ("name", "status", "Chamfer", "seconds", "error"):
            table.add_column(col)
        for r in report["rows"]:
            problem = r.get("error") or (f"not printable: {', '.join(r['unprintable'])}"
                                         if r.get("unprintable") else "")
            table.add_row(Text(r["name"]), r["status"], f"{r['chamfer']:.4f}" if "chamfer" in r else "",
                          f"{r.get('seconds', 0):.1f}", Text(problem))
        err.print(table)
    unprintable = [r for r in report["rows"] if r.get("unprintable")]
    for r in unprintable:
        _say("yellow", "warning", f"{r['name']}: {len(r['unprintable'])} frame(s) are not printable solids: "
                                  f"{', '.join(r['unprintable'])}")
    if report["counts"]["failed"] or unprintable:
        raise typer.Exit(1)


@app.command(
    short_help="Train the interpolation across a collection of meshes.",
    epilog=(
        "Examples:\n\n\b\n"
        "  python examples/collection.py --count 300 --out data/collection\n\n\b\n"
        "  sculpt train data/collection --out models/default.pt --iterations 3000\n\n\b\n"
        "  torchrun --nproc_per_node 4 -m sculpt_cli.cli train data/big \\\n"
        "      --out models/big.pt"
    )
)
def train(
    data_dir: Path = typer.Argument(..., metavar="DATA_DIR", help="Folder of meshes (any format sculpt reads)."),
    out: Path = typer.Option(..., "--out", "-o", help="Checkpoint path (.pt); a loss-curve PNG goes beside it."),
    steps: int = typer.Option(8, "--steps", "-n", help="T, the learned steps."),
    iterations: Optional[int] = typer.Option(
        None, "--iterations",
        help=f"Training iterations, {_TRAIN.iterations} by default; with --resume, a larger number extends the "
             "run."),
    pairs: int = typer.Option(4, "--pairs", help="(source, target) pairs per iteration."),
    lr: float = typer.Option(_TRAIN.lr, "--lr", help="Peak learning rate (cosine decay)."),
    encode_source: bool = typer.Option(
        _TRAIN.encode_source, "--encode-source/--target-code-only",
        help="Steps also see the source's code E(X_a) (not in the paper; measured better zero-shot)."),
    encoder_scale: float = typer.Option(
        _TRAIN.encoder_input_scale, "--encoder-scale", help="Factor on the coordinates entering the encoder (1 = the first models')."),
    seed: int = typer.Option(0, help="Random seed."),
    device: str = typer.Option("cpu", help="Torch device."),
    val_every: int = typer.Option(250, help="Validate every N iterations."),
    checkpoint_every: int = typer.Option(500, help="Checkpoint every N iterations."),
    max_shapes: int = typer.Option(100_000, help="Use at most this many shapes."),
    resume: bool = typer.Option(False, "--resume",
                                help="Continue from the checkpoint at --out, with its own settings."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing checkpoint."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress on stderr."),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks."),
) -> None:
    """Train the interpolation across a collection of meshes, for zero-shot blends."""
    from .errors import OutputError
    from .pipeline.train import TrainConfig, train as run_train

    show = not quiet and err.is_terminal and os.environ.get("RANK", "0") == "0"
    with _reported(debug):
        if out.exists() and not (force or resume):
            raise OutputError(f"{out}: already exists; pass --force to overwrite or --resume to continue")
        extend_to = iterations if resume else None
        iterations = _TRAIN.iterations if iterations is None else iterations
        config = TrainConfig(fit=train_fit_defaults(steps=steps, iterations=iterations, lr=lr, seed=seed,
                                                    device=device, encode_source=encode_source,
                                                    encoder_input_scale=encoder_scale),
                             pairs_per_iteration=pairs, val_every=val_every, checkpoint_every=checkpoint_every,
                             max_shapes=max_shapes)
        with Progress(TextColumn("train"), BarColumn(), TextColumn("{task.fields[info]}"), TimeElapsedColumn(),
                      console=err, disable=not show) as bar:
            task = bar.add_task("train", total=iterations, info="")

            def on_progress(it: int, total: int, info: dict) -> None:
                val = f", held-out Chamfer {info['val']:.4f}" if info.get("val") is not None else ""
                bar.update(task, completed=it, total=total, info=f"loss {info['loss']:.4f}{val}")

            summary = run_train(data_dir, out, config, resume=resume, extend_to=extend_to, progress=on_progress)
    if summary.get("rank", 0) == 0:  # under torchrun only rank 0 reports
        for skip in summary.get("skipped", []):
            _say("yellow", "skipped", skip["error"])
        typer.echo(json.dumps(summary, indent=2) if as_json else summary["checkpoint"])


def stop_on_sigterm(on_stop=None) -> None:
    """Make SIGTERM (``kill``, a scheduler, ``docker stop``) stop sculpt as Ctrl-C does: the
    run unwinds, removing its temporary files, and exits 130, instead of dying where it
    stands with ``.part`` files left in its output folder. ``on_stop()``, if given, runs
    first (a batch worker's note to begin no more rows)."""
    import signal

    def _stop(signum, frame):
        if on_stop is not None:
            on_stop()
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _stop)


def run() -> None:
    """Console-script entry point."""
    stop_on_sigterm()
    app()


if __name__ == "__main__":
    run()
