"""``batch``: many blends from a table of pairs, in parallel, resumable.

A pairs table is CSV (header row) or JSON Lines with columns ``source,target`` and optional
``steps,size,faces,seed,name,format``. Relative paths are relative to the table's folder
(or the working directory when the table comes from stdin).
"""

from __future__ import annotations

import csv
import io
import json
import logging
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

from ..config import BlendConfig, ExportConfig, FitConfig
from ..errors import InputError, UsageError, user_error
from ..geometry.io import check_writable_dir, folder_meshes, mesh_stem, write_atomic
from .device import default_threads, usable_cores

OPTIONAL = {"steps": int, "size": float, "faces": int, "seed": int, "name": str, "format": str}


@dataclass
class BatchRow:
    """One blend of a batch.

    Attributes:
        source, target: mesh paths.
        name: output sub-folder (default ``<source stem>__<target stem>``).
        steps, size, faces, seed, format: per-row overrides (``None``: the batch defaults).
    """

    source: str
    target: str
    name: str
    steps: int | None = None
    size: float | None = None
    faces: int | None = None
    seed: int | None = None
    format: str | None = None


#: The longest row name sculpt makes up, in UTF-8 bytes: a row's folder, well inside the 255
#: bytes most file systems allow a name (two long file names joined went over it).
MAX_NAME_BYTES = 200


def pair_name(source: str, target: str) -> str:
    """A row's default name, ``<source>__<target>`` (each the file's name or stem): each
    side cut to fit :data:`MAX_NAME_BYTES` if need be, then a digest of the whole, so
    names cut alike stay apart."""
    name = f"{source}__{target}"
    if len(name.encode()) <= MAX_NAME_BYTES:
        return name
    import hashlib

    keep = (MAX_NAME_BYTES - len("__") - len("-12345678")) // 2
    cut = [side.encode()[:keep].decode("utf-8", "ignore") for side in (source, target)]
    return f"{cut[0]}__{cut[1]}-{hashlib.sha1(name.encode()).hexdigest()[:8]}"


def _row(raw: dict, where: str, base: Path) -> BatchRow:
    raw = {str(k).strip().lower(): (v.strip() if isinstance(v, str) else v) for k, v in raw.items() if k}
    for key in ("source", "target"):
        if not raw.get(key):
            raise InputError(f"{where}: missing '{key}'")
    values = {}
    for key, kind in OPTIONAL.items():
        v = raw.get(key)
        if v in (None, ""):
            continue
        try:
            values[key] = kind(v)
        except (TypeError, ValueError):
            raise InputError(f"{where}: {key}={v!r} is not a valid {kind.__name__}") from None
    src, tgt = (_beside_table(raw[k], where, base) for k in ("source", "target"))
    name = values.pop("name", None) or pair_name(mesh_stem(src), mesh_stem(tgt))
    return BatchRow(source=src, target=tgt, name=name, **values)


def _beside_table(path: str, where: str, base: Path) -> str:
    """A table's path, relative to the table's folder ``base`` unless absolute; ``~`` or
    ``~user`` at its start is the home folder, as a shell would read it (no shell reads a table).

    Raises:
        InputError: the path is missing there but exists from the working directory (a table
            written for the shell's folder): said at once, not as a failure of every row.
    """
    p = Path(path)
    if path.startswith("~"):
        p = Path(os.path.expanduser(path))  # left as it was where there is no such user
    if p.is_absolute():
        return str(p)
    if not (base / p).exists() and p.exists() and base.resolve() != Path.cwd().resolve():
        raise InputError(f"{where}: {path}: not found beside the table ({base / p}), though it is in the "
                         f"working directory; paths in a pairs table are relative to the table's folder "
                         f"({base}): write them relative to it, or absolute")
    return str(base / p)


def decode_table(data: bytes) -> str:
    """A pairs table's text from its bytes as spreadsheets save them: UTF-8 (with or without
    a byte-order mark), UTF-16 (Excel's "Unicode text"), else Windows-1252 (Excel's plain
    "CSV" on a Western system), so ``Stühle.obj`` in a path stays itself."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return data.decode("utf-16", errors="replace")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("cp1252", errors="replace")


def read_pairs(text: str, origin: str, base: Path) -> list[BatchRow]:
    """Parse a CSV or JSON Lines pairs table. The CSV's fields may be separated by commas,
    semicolons (a spreadsheet saved as CSV where the comma is the decimal separator) or tabs,
    whichever its header line uses, and it may begin with a byte-order mark.

    Raises:
        InputError: a row without source/target, a bad value, duplicate names, no rows.
    """
    text = text.removeprefix("\ufeff")  # Excel's "CSV UTF-8" begins with one
    stripped = text.lstrip()
    rows: list[BatchRow] = []
    if stripped.startswith("{"):
        for n, line in enumerate(text.splitlines(), 1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise InputError(f"{origin}:{n}: not a JSON object ({exc.msg})") from None
            if not isinstance(obj, dict):
                raise InputError(f"{origin}:{n}: not a JSON object")
            rows.append(_row(obj, f"{origin}:{n}", base))
    else:
        header = stripped.split("\n", 1)[0]
        delimiter = next((d for d in (",", ";", "\t") if d in header), ",")
        reader = csv.DictReader(io.StringIO(text), delimiter=delimiter)
        if not reader.fieldnames or "source" not in [f.strip().lower() for f in reader.fieldnames]:
            raise InputError(f"{origin}: expected a CSV header with 'source,target' or JSON Lines")
        for n, raw in enumerate(reader, 2):
            rows.append(_row(raw, f"{origin}:{n}", base))
    if not rows:
        raise InputError(f"{origin}: no pairs")
    names = [r.name for r in rows]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise InputError(f"{origin}: duplicate output names {sorted(dup)}; add a 'name' column")
    return rows


def all_pairs(folder: Path) -> list[BatchRow]:
    """Every ordered pair of the mesh files in ``folder``."""
    files = folder_meshes(folder)
    if len(files) < 2:
        raise InputError(f"{folder}: --all-pairs needs at least two mesh files, found {len(files)}")
    stems = [mesh_stem(p) for p in files]
    # cube.stl beside cube.obj: both would write DIR/cube__.../, so such files go by their whole name
    label = {p: s if stems.count(s) == 1 else p.name for p, s in zip(files, stems)}
    return [BatchRow(str(a), str(b), pair_name(label[a], label[b])) for a in files for b in files if a != b]


def _config(row: BatchRow, defaults: BlendConfig, threads: int) -> BlendConfig:
    fit = FitConfig(**{**asdict(defaults.fit), "threads": threads})
    exp = ExportConfig(**{**asdict(defaults.export), "workers": defaults.export.workers or threads})
    if row.steps is not None:
        fit.steps = row.steps
    if row.seed is not None:
        fit.seed = row.seed
    if row.size is not None:
        exp.size_mm = row.size
    if row.faces is not None:
        exp.faces = row.faces
    if row.format is not None:
        exp.format = row.format
    exp.force = True  # resume decides what to skip; a row that runs owns its folder
    return replace(defaults, fit=fit, export=exp)  # every other setting as the batch's defaults


def is_complete(row_dir: Path) -> bool:
    """A row is complete when its blend.json exists and names only files that exist."""
    report = row_dir / "blend.json"
    if not report.is_file():
        return False
    try:
        frames = json.loads(report.read_text())["frames"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return bool(frames) and all((row_dir / f["file"]).is_file() for f in frames)


#: Set in a worker process told to stop (SIGTERM): the rows already handed to it are not begun.
_STOPPING = False


def _stop_rows() -> None:
    global _STOPPING
    _STOPPING = True


def run_row(row: BatchRow, out_dir: str, defaults: BlendConfig, threads: int = 1) -> dict:
    """Blend one row; never raises for a bad row (the error goes in the result)."""
    from .blend import blend

    if _STOPPING:
        raise KeyboardInterrupt

    t0 = time.perf_counter()
    result = {"name": row.name, "source": row.source, "target": row.target}
    try:
        r = blend(row.source, row.target, Path(out_dir) / row.name, _config(row, defaults, threads))
        result.update(status="ok", files=[str(p) for p in r.files], report=str(r.report_path),
                      chamfer=r.report["metrics"]["learned"]["final_chamfer"]["chamfer"],
                      timings_s=r.report["timings_s"])
        if r.unprintable:  # written, but not solids: the CLI warns and exits 1, as blend does
            result["unprintable"] = r.unprintable
    except Exception as exc:  # noqa: BLE001 - one bad row must not stop the batch
        known = user_error(exc)
        result.update(status="failed", error=str(known) if known is not None
                      else f"internal error: {type(exc).__name__}: {exc}")
    result["seconds"] = round(time.perf_counter() - t0, 3)
    return result


def _memory_gb() -> float:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 2**30
    except (AttributeError, ValueError, OSError):  # not on a POSIX system
        return 16.0


#: Memory one blend may take (the 160k-vertex benchmark source peaks at 1.5 GB).
_GB_PER_WORKER = 2.0


def default_workers() -> int:
    """One single-threaded worker per usable core, at most 8 and one per 2 GB of memory.

    A fit is a chain of small matrix products that a second torch thread speeds up by 15 %
    at most (and slows badly when the cores are busy), so two one-thread blends side by side
    finish a batch about 1.6x sooner than one two-thread blend at a time
    (benchmarks/RESULTS.md, "batch throughput")."""
    return max(1, min(usable_cores(), 8, int(_memory_gb() // _GB_PER_WORKER)))


def run_batch(
    rows: list[BatchRow],
    out_dir: str | os.PathLike,
    defaults: BlendConfig | None = None,
    *,
    workers: int | None = None,
    resume: bool = False,
    dask_address: str | None = None,
    on_row: Callable[[dict], None] | None = None,
) -> dict:
    """Run every row; write ``out_dir/batch.json``; return its content.

    Rows run in ``workers`` processes (or on the Dask cluster at ``dask_address``). With
    ``resume``, rows whose folder is complete are skipped. A failing row is recorded and the
    others go on. ``batch.json`` is rewritten after every row, so an interrupted batch
    leaves an accurate record.
    """
    defaults = (defaults or BlendConfig()).validate()
    out = check_writable_dir(out_dir)
    workers = workers or default_workers()
    if workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    threads = max(1, min(default_threads(), usable_cores() // workers))
    results: dict[str, dict] = {}
    todo = []
    for row in rows:
        if resume and is_complete(out / row.name):
            frames = json.loads((out / row.name / "blend.json").read_text())["frames"]
            results[row.name] = {"name": row.name, "source": row.source, "target": row.target,
                                 "status": "skipped", "report": str(out / row.name / "blend.json"),
                                 "files": [str(out / row.name / f["file"]) for f in frames]}
        else:
            todo.append(row)
    t0 = time.perf_counter()

    def record(res: dict) -> None:
        results[res["name"]] = res
        _write_report(out, rows, results, defaults, time.perf_counter() - t0)
        if on_row:
            on_row(res)

    for res in list(results.values()):
        if on_row:
            on_row(res)
    if dask_address:
        from distributed import Client, as_completed as dask_completed

        with Client(dask_address) as client:
            futures = [client.submit(run_row, r, str(out), defaults, threads, pure=False) for r in todo]
            for fut in dask_completed(futures):
                record(fut.result())
    elif workers == 1 or len(todo) <= 1:
        for r in todo:
            record(run_row(r, str(out), defaults, threads))
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = mp.get_context("spawn")  # torch and fork do not mix
        level = logging.getLogger("trimesh").level  # the caller's (the CLI quiets trimesh's warnings)
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                                 initargs=(level,)) as pool:
            futures = [pool.submit(run_row, r, str(out), defaults, threads) for r in todo]
            try:
                for fut in as_completed(futures):
                    record(fut.result())
            except BaseException:
                for f in futures:
                    f.cancel()
                for child in mp.active_children():  # rows still running stop as this process does
                    child.terminate()
                raise
    return _write_report(out, rows, results, defaults, time.perf_counter() - t0)


def _worker_init(trimesh_log_level: int) -> None:
    """A batch worker process logs trimesh's messages as the process that started it does, and
    like the CLI shows no library warnings unless it shows trimesh's (``--debug``)."""
    from ..cli import stop_on_sigterm

    stop_on_sigterm(_stop_rows)  # a terminated worker removes its row's temporary files
    logging.getLogger("trimesh").setLevel(trimesh_log_level)
    if trimesh_log_level >= logging.ERROR:
        import warnings

        warnings.simplefilter("ignore")


def _write_report(out: Path, rows, results: dict, defaults: BlendConfig, seconds: float) -> dict:
    from .. import __version__

    ordered = [results.get(r.name, {"name": r.name, "source": r.source, "target": r.target,
                                    "status": "pending"}) for r in rows]
    counts = {s: sum(1 for r in ordered if r["status"] == s) for s in ("ok", "failed", "skipped", "pending")}
    report = {"sculpt": "batch", "version": __version__, "config": defaults.as_dict(),
              "counts": counts, "seconds": round(seconds, 3), "rows": ordered}
    with write_atomic(out / "batch.json") as tmp:
        tmp.write_text(json.dumps(report, indent=2) + "\n")
    return report
