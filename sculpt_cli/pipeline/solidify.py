"""``check`` and ``repair`` for whole files: the printability report and the repair command."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..config import check_size_mm
from ..errors import InputError, OutputError, UsageError
from ..geometry import load_mesh
from ..geometry.io import check_format, check_input_path, mesh_stem
from ..geometry.sampling import mostly_flat_sheet, mostly_sheet, sheet_windings
from ..printable import make_printable, place_on_bed, write_mesh
from ..printable.export import mesh_bytes
from ..printable.repair import place_repaired
from ..printable.solid import (TINY_BODY_SIDE, inspect_solid, shared_edges, solid_of, surface_ray_distances,
                               tiny_bodies, tiny_body_volume)


def thinnest_wall(vertices: np.ndarray, faces: np.ndarray, samples: int = 2048, seed: int = 0,
                  manifold=None) -> float | None:
    """Estimate the thinnest wall: from area-uniform surface samples, cast a ray inward
    along the face normal and measure the distance to the next surface; return the 2nd
    percentile (the thinnest 2 % of the surface, not one stray sample).

    A ray counts as crossing a wall where the face it meets looks back at it (within
    :data:`WALL_FACING` of opposite: a slab's far side, a rod's, a thin fin's); one that leaves
    through a face meeting its own at a blunter angle crossed the corner of a solid (near a
    pyramid's edge every ray is short, though nothing there is a wall) and counts as thick.
    A part with walls on under 2 % of its surface (a pyramid, a cone) reads the median
    distance through it instead. (A 50 mm triangular pyramid read 0.34 mm, under the 0.4 mm
    note, before walls were told from corners.)

    2,048 rays cast at once (:func:`~sculpt_cli.printable.solid.surface_ray_distances`) keep
    the estimate stable from seed to seed (with the 256 rays cast one by one before, frame 8
    of the README pair read 0.08-0.27 mm over five seeds).

    ``None`` when the mesh is not a valid solid. ``manifold`` is the mesh's
    :func:`~sculpt_cli.printable.solid.solid_of`, when the caller already has it.
    """
    m = manifold if manifold is not None else solid_of(vertices, faces)
    if m is None:
        return None
    t, cos = surface_ray_distances(vertices, faces, samples, seed, facing=True)
    met = np.isfinite(t)
    if not met.any():
        return None
    walls = np.sort(np.where(cos[met] <= -np.cos(np.radians(WALL_FACING)), t[met], np.inf))
    at = 0.02 * (len(walls) - 1)  # the 2nd percentile, interpolated as np.percentile does
    lo, hi = walls[int(np.floor(at))], walls[int(np.ceil(at))]
    if not np.isfinite(hi):  # walls on under 2 % of the surface
        return float(np.median(t[met]))
    return float(lo + (hi - lo) * (at - np.floor(at)))


#: Degrees from opposite within which the face an inward ray meets makes it a wall's far side
#: (a fin tapering to 45 degrees or less is a wall; a 70.5-degree tetrahedron edge is not).
WALL_FACING = 45.0


def check_file(path: str | os.PathLike, *, max_faces: int | None = None) -> dict:
    """Printability report of one mesh file (its units are taken as millimetres).

    Raises:
        InputError: unreadable or unusable file.
    """
    loaded = load_mesh(path, max_faces=max_faces)
    v, f = np.asarray(loaded.mesh.vertices), np.asarray(loaded.mesh.faces)
    seen = inspect_solid(v, f)  # welded and built once, for every line of the report
    c, m = seen.check, seen.manifold
    lo, hi = v.min(axis=0), v.max(axis=0)
    body_volumes = sorted((_sig(x) for x in seen.part_volumes), reverse=True)
    longest = float((hi - lo).max()) if len(v) else 0.0
    notes = []
    if 0 < longest < MIN_PLAUSIBLE_MM or longest > MAX_PLAUSIBLE_MM:
        notes.append(_units_note(longest, loaded.units))
    if c.crossings_uncounted:
        notes.append("more overlapping triangles than sculpt can count crossings for (a triangle soup?); "
                     "`sculpt repair` rebuilds it as one solid")
    elif not c.printable:
        notes.append(_what_repair_does(c, v, f))
    joints = shared_edges(seen.welded_vertices, seen.welded_faces, welded=True)
    if joints:
        notes.append(f"{joints} edge(s) shared by more than two faces: parts touch along an edge "
                     "with zero width there (most slicers accept it; the joint may print fused or apart)")
    tiny = tiny_bodies(seen.welded_vertices, seen.welded_faces) if c.closed_outward else 0
    if tiny:
        notes.append(f"{tiny} bod{'y' if tiny == 1 else 'ies'} smaller than {_sig(tiny_body_volume(v), 2):g} mm3 "
                     f"(a cube {TINY_BODY_SIDE:g} of the diagonal on a side): specks no printer makes, which "
                     "slicers leave out and a print service counts as shells; `sculpt repair` drops them")
    wall = thinnest_wall(v, f, manifold=m)
    if wall is not None and longest >= MIN_PLAUSIBLE_MM and wall < MIN_WALL_NOTE_MM:
        notes.append(f"thinnest wall about {wall:.3g} mm: under {MIN_WALL_NOTE_MM} mm most printers "
                     "leave it out or break it")
    return {
        "file": str(loaded.path),
        "printable": c.printable,
        "watertight": c.watertight,
        "winding_consistent": loaded.report.winding_consistent,
        "manifold_status": c.status,
        "volume_mm3": _sig(c.volume),
        "body_volumes_mm3": body_volumes,
        "bodies": int(loaded.report.bodies),
        "genus": c.genus if c.watertight else None,
        "self_intersections": c.self_intersections,
        "shared_edges": joints,
        "tiny_bodies": tiny,
        "faces": int(len(f)),
        "bbox_mm": [_sig(x) for x in (hi - lo)],
        "units": loaded.units,  # declared by the file and converted to mm (None: mm, or none declared)
        "thinnest_wall_mm": _sig(wall) if wall is not None else None,
        "cleaning": loaded.report.as_dict(),
        "notes": notes,
    }


def _what_repair_does(c, v: np.ndarray, f: np.ndarray) -> str:
    """The note on a mesh ``v (V, 3)``, ``f (F, 3)`` that is not printable: what is wrong, and
    the command that mends it."""
    ext = np.ptp(v, axis=0) if len(v) else np.zeros(0)
    if len(ext) and float(ext.min()) <= 1e-6 * float(ext.max()):
        return ("a flat sheet with nothing inside: `sculpt repair --min-wall MM` prints it as a plate "
                "that thick")
    windings = None if c.watertight else sheet_windings(v, f)
    if mostly_flat_sheet(windings):
        return ("an open sheet with nothing to enclose (a relief, a height field): `sculpt repair --min-wall MM` "
                "prints it as a wall that thick")
    if mostly_sheet(windings):
        return ("an open sheet (a bowl with no thickness, a scan of one side): `sculpt repair` fills what it "
                "curves around and closes the opening; `--min-wall MM` prints the sheet itself as a wall that thick")
    if not c.watertight:
        return "not a closed solid (holes, or loose triangles): `sculpt repair` rebuilds it as one"
    if c.self_intersections:
        return f"{c.self_intersections} crossing triangle pair(s): `sculpt repair` mends them"
    if c.nested_bodies:
        n = c.nested_bodies
        return (f"{n} bod{'y' if n == 1 else 'ies'} inside another, wound the same way (the material between "
                "is enclosed twice, which slicers print solid or hollow, each their own way): `sculpt repair` "
                "joins them into one solid; if a hollow is meant, the inner wall's faces need flipping")
    return "not a printable solid: `sculpt repair` rebuilds it as one"


def _units_note(longest: float, declared: str | None) -> str:
    """The note on a part ``longest`` mm long, too small or too large to be meant in
    millimetres; ``declared``: the unit the file declares (its coordinates were read in it)."""
    large = longest > MAX_PLAUSIBLE_MM
    size = f"longest side {longest:.3g} mm" + (": larger than any printer's build volume" if large else "")
    if declared:
        # glTF's coordinates are metres by its specification, and exporters that write a
        # model's millimetres into it unscaled make it a thousand times too large
        question = (f"read in {declared}, as the file declares: were its coordinates written in another unit"
                    + (" (millimetres, say)?" if large else "?"))
    elif large:
        question = "is the file in micrometres or another unit?"
    else:  # the units a part this small would have been modelled in, at the size each gives
        sizes = [f"{unit} ({longest * mm:.3g} mm)" for unit, mm in (("inches", 25.4), ("centimetres", 10.0),
                                                                  ("metres", 1000.0))
                 if PLAUSIBLE_PART_MM[0] <= longest * mm <= PLAUSIBLE_PART_MM[1]]
        question = (f"is the file in {' or '.join(sizes)}?" if sizes else "is the file in another unit?")
    return f"{size}; {question} `sculpt repair --size MM` rescales it"


#: A part whose longest side is under this many millimetres is most likely in other units:
#: inches, where CAD in imperial units writes a 2 inch part as 2 (PrusaSlicer asks the same of
#: an object under 3 mm), centimetres or metres.
MIN_PLAUSIBLE_MM = 3.0

#: The sizes, mm, a part read too small is offered in (the units that would make it so long).
PLAUSIBLE_PART_MM = (10.0, 1000.0)

#: A part whose longest side is over this many millimetres (2 m; the largest desktop printers
#: build about 1 m) is most likely in other units too (micrometres, or a scan's raw units).
MAX_PLAUSIBLE_MM = 2000.0

#: Walls thinner than this (a common 0.4 mm nozzle's line width) get a note in the report.
MIN_WALL_NOTE_MM = 0.4


def _sig(x: float, digits: int = 6) -> float:
    """``x`` to ``digits`` significant figures (tiny parts keep their size in the report)."""
    return float(f"{float(x):.{digits}g}")


def repair_file(
    source: str | os.PathLike,
    out: str | os.PathLike | BinaryIO,
    *,
    faces: int = 50_000,
    size_mm: float | None = 100.0,
    fmt: str | None = None,
    force: bool = False,
    max_faces: int | None = None,
    min_wall_mm: float = 0.0,
) -> dict:
    """Any mesh file to a printable solid file; returns what was done.

    Args:
        source: input mesh.
        out: output path; its extension picks the format unless ``fmt`` is given. A folder
            (one that exists, or a path ending in ``/``, created) gets the file ``<source
            stem>.stl`` (or ``fmt``) inside it. Never ``source``. Or a binary stream (the
            CLI's ``--out -``: standard output), which gets the file's bytes once all is done.
        faces: triangle budget.
        size_mm: scale the longest extent to this and rest on z = 0 (``None``: keep units).
        fmt: ``stl``, ``obj``, ``ply`` or ``3mf``.
        force: overwrite ``out`` if it exists.
        max_faces: refuse inputs with more triangles than this.
        min_wall_mm: a mesh that must be rebuilt is pushed out by half this (mm once
            ``size_mm`` has scaled it, else the file's units), so a sheet or surface that
            encloses nothing (which is otherwise refused) prints as a wall this thick.

    Raises:
        SculptError: bad input, bad options, unwritable output, or a mesh that cannot be
            made printable (nothing is written then).
    """
    source = check_input_path(source)
    stream = out if hasattr(out, "write") else None
    if stream is None:
        folder = str(out).endswith(("/", os.sep))  # Path() drops the slash that says "a folder"
        out = Path(out)
        if folder or out.is_dir():  # a folder: the repaired file goes inside it, named after the input
            out = out / f"{mesh_stem(source)}.{check_format(fmt or 'stl')}"
        fmt = check_format(fmt or out.suffix.lstrip(".") or "stl")
        if out.exists() and out.resolve() == source.resolve():
            raise OutputError(f"{out}: is the input file; write the repaired mesh elsewhere")
        if out.exists() and not force:
            raise OutputError(f"{out}: already exists; pass --force to overwrite")
    else:
        fmt = check_format(fmt or "stl")
    if size_mm is not None:
        check_size_mm(size_mm)
    if faces < 4:
        raise UsageError(f"--faces must be at least 4, got {faces}")
    if not 0 <= min_wall_mm < math.inf:
        raise UsageError(f"--min-wall must be >= 0 mm, got {min_wall_mm}")
    loaded = load_mesh(source, max_faces=max_faces)
    v, f = np.asarray(loaded.mesh.vertices), np.asarray(loaded.mesh.faces)
    if size_mm is not None:
        v = place_on_bed(v, size_mm)  # scale first, so tolerances are in mm
    v2, f2, rec = make_printable(v, f, faces, thicken=min_wall_mm / 2)
    if size_mm is not None and rec.after.printable:
        v2 = place_repaired(v2, rec, size_mm, f2)
    if not rec.after.printable:
        if rec.after.status == "NoVolume":
            raise InputError(f"{loaded.label}: encloses no volume (a flat sheet or open surface "
                             "with nothing inside); pass --min-wall MM to print it as a wall that thick")
        raise InputError(f"{loaded.label}: could not be made a printable solid "
                         f"(status {rec.after.status}, volume {rec.after.volume:.3g})")
    if stream is None:
        write_mesh(out, v2, f2, fmt, force=True)
    else:
        try:
            stream.write(mesh_bytes(v2, f2, fmt))
            stream.flush()
        except OSError as exc:  # a closed pipe (| head), a full disk behind a redirection
            raise OutputError(f"standard output: could not be written ({exc.strerror or exc})") from exc
    return {"input": loaded.summary(), "output": str(out) if stream is None else "<stdout>", "format": fmt,
            "faces": int(len(f2)), "repair": rec.as_dict()}
