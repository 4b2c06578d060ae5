"""Every hyperparameter sculpt uses, in dataclasses with one docstring per field.

The resolved configuration is written next to every output (``blend.json``), so any
result can be reproduced from its folder alone.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

from .errors import UsageError


@dataclass
class FitConfig:
    """How the interpolation network is built and fitted to one (source, target) pair."""

    steps: int = 8
    """T, the number of learned steps; each step's points make one output frame."""

    hidden: int = 64
    """Width of every MLP (the encoder's and each step's)."""

    layers: int = 2
    """Hidden layers in each step MLP ``h_t``."""

    input_scale: float = 10.0
    """Factor on the (unit-diagonal) coordinates entering each step MLP. Larger values let
    the small MLPs bend more sharply (less spectral bias) at the risk of wrinkles."""

    input_scale_last: float = 20.0
    """The last step's coordinate factor; the steps' factors run geometrically from
    ``input_scale`` (step 1) to this (step T), so early steps make broad moves and later
    ones can bend more sharply; 0 = ``input_scale`` for every step (before the tenth
    session). Measured on the benchmark's 12 pairs at seeds 0-2 (400 iterations): mean
    Chamfer 0.0093 with 10 for every step, 0.0081 with 10 -> 20 (worst pair 0.0148-0.0154 ->
    0.0124-0.0129), the same fit time, worst middle-frame flipped 0.3 %; 20 for every step
    reached 0.0086 but let chair -> airplane drift (0.0139-0.0145 at two seeds)."""

    activation: str = "silu"
    """Activation of every MLP: ``silu`` or ``tanh``. Measured on 2 CPU cores: a
    forward+backward of the 8 step MLPs takes 9 ms with tanh and 20 ms with SiLU, but a
    whole fit only about 20 % less, and tanh fitted worse (6 hard pairs, 400 iterations:
    mean Chamfer 0.0100 vs 0.0087, one pair with 10 % flipped faces), so SiLU stays."""

    code_dim: int = 64
    """Size of the Deep Sets code ``z = E(X_b)``."""

    encode_source: bool = False
    """Also give every step the source's code ``E(X_a)`` (same encoder, box-aligned source
    samples): ``h_t(p, [E(X_b), E(X_a)])``. Not in the paper, whose steps see only the
    target's code. For one pair it changes nothing (both codes are constants); for a model
    trained across a collection it tells the steps which shape the points come from."""

    encoder_width: int = 0
    """Width of the encoder's MLPs; 0 = ``hidden``. Only a trained model's zero-shot codes
    depend on the encoder's quality (a per-pair fit's code is one learned constant)."""

    encoder_layers: int = 2
    """``Linear`` layers of the encoder's per-point MLP ``phi``."""

    encoder_input_scale: float = 1.0
    """Factor on the coordinates entering the encoder (as ``input_scale`` for the steps), so
    its per-point features can resolve thin parts, not only the overall proportions."""

    iterations: int = 400
    """Most optimisation iterations; fitting may stop earlier on a plateau."""

    lr: float = 3e-3
    """Adam learning rate at the start; halved at each plateau."""

    batch_points: int = 512
    """Source surface points (area-uniform) mapped and matched per iteration. The cost
    of one iteration depends on this, not on the source's vertex count."""

    batch_edges: int = 256
    """Source mesh edges (one-ring pairs) drawn per iteration for the neighbourhood term;
    used only when ``edges_from_faces`` is off or the face terms are off."""

    edges_from_faces: bool = True
    """Take the neighbourhood term's edges from the ``batch_faces`` faces the folding and
    area terms already follow (3 edges a face) instead of drawing ``batch_edges`` more edges,
    so no extra points go through the network: 896 instead of 1,408 points an iteration."""

    target_points: int = 1024
    """Target surface points per iteration: the Chamfer target, and the set ``E`` encodes."""

    encoder_points: int = 256
    """Target points the encoder ``E`` reads (one fixed subset of the pool, at most all of
    it); 0 = ``target_points``. In a per-pair fit the code is one learned constant whatever ``E``
    reads, so a small set costs less and fits as well: on the 12 benchmark pairs, 256 points
    gave the same mean Chamfer as 1,024 (0.0090) with 12 % less fit time. Trained models
    read ``target_points`` (their ``E`` must tell shapes apart)."""

    target_pool: int = 20_000
    """Area-uniform samples of the target drawn once; each iteration uses a fresh subset."""

    chamfer_weight: float = 1.0
    """Weight of the Chamfer distance between the last step's points and the target."""

    neighbourhood_weight: float = 1e-2
    """Weight of the scale-free neighbourhood (edge-length) term."""

    fold_weight: float = 0.1
    """Weight of the folding term: sampled faces whose normal turns by more than
    ``fold_margin`` in one step (see ``losses.folding``). Not in the paper; 0 turns it off."""

    area_weight: float = 1.0
    """Weight of the area-change term: sampled faces whose area share changes by more than
    ``area_factor`` since the source. Not in the paper; 0 turns it off."""

    volume_weight: float = 0.0
    """Weight of the volume term (see ``losses.volume``): a frame whose enclosed volume,
    estimated on the ``batch_faces`` followed faces, is under ``volume_floor`` of a volume
    going geometrically from the source's to the target's (both closed; else no term). Not in
    the paper. 0 (off) for a first fit: its estimate is noisy (a standard deviation of 0.2-0.5
    of the volume from one batch's 128 faces on the chair and the vase), and at 1 in every fit
    (a first version, the origin held constant) it moved the benchmark's pairs (mean Chamfer
    0.0070 -> 0.0083, vase -> chair 0.0051 -> 0.0094); ``blend`` turns it on for a second fit
    of a pair whose first one ended inside out (``BlendConfig.refit_volume_weight``)."""

    volume_floor: float = 0.5
    """Share of its expected volume under which a frame's enclosed volume costs."""

    batch_faces: int = 128
    """Source faces (drawn uniformly) followed through every step per iteration for the
    folding and area terms."""

    fold_margin: float = 0.5
    """Cosine between a face's normals in consecutive steps below which it costs
    (0.5 = a turn of 60 degrees; a flipped face has -1)."""

    area_factor: float = 4.0
    """Area growth or shrinkage of a face (relative to the whole surface's) that is free."""

    chamfer_form: str = "l1"
    """``squared`` (the usual Chamfer distance) or ``l1`` (unsquared nearest distances)."""

    coverage_weight: float = 1.0
    """Weight of the target-to-source half of the Chamfer distance relative to the other
    half; above 1 it pulls harder on target parts the source does not reach yet."""

    coverage_from_all: bool = True
    """The target-to-source half of the Chamfer term finds each target point's nearest among
    every mapped point of the batch (the 512 samples and the 384 corners of the followed faces)
    instead of the samples alone, whose spacing on the last surface is otherwise a floor under
    that half (and, on a curved surface, pulls the samples inwards). Measured on the 12
    benchmark pairs (benchmarks/RESULTS.md, fourteenth session): mean Chamfer 0.0081 -> 0.0074
    at seed 0, every one of the 10 example pairs through the CLI closer (vase -> mug 0.0074 ->
    0.0050, though it still grows no handle at this seed), as many frames keeping the
    source's triangles (85 of 96, as without it under the same repair), about 0.4 ms more an
    iteration (0.15-0.2 s a fit). Off: the samples alone, as before."""

    coverage_facing: float = 0.2
    """The Chamfer term's coverage half pairs a target point with its nearest mapped point,
    unless that point faces away from it (their unit normals' dot product below 0): then with
    the mapped point nearest in ``(position, coverage_facing * normal)`` space. Without it the
    inside of a cup, a bowl or a vase is "covered" by the outside of a solid lump just behind
    its wall, so a ball fitted to a bowl stayed a ball; with it the inside pulls in surface
    that faces it. A sample's normal is its face's on the last step's surface (refreshed every
    ``frame_area_every`` iterations), a followed face's corner the face's in this iteration.
    Not in the paper; 0 turns it off. Measured (benchmarks/RESULTS.md, fifteenth session,
    seeds 0 / 1): ball -> bowl 0.0211 / 0.0210 -> 0.0025 / 0.0027, ball -> mug 0.0150 / 0.0153
    -> 0.0071 / 0.0061, a 642-vertex sphere -> cup 0.0168 / 0.0157 -> 0.0041 / 0.0047; the 12
    benchmark pairs 0.0076 / 0.0078 -> 0.0074 / 0.0072 in mean Chamfer, about as many frames
    keeping the source's triangles (85 / 82 of 96 against 86 / 83). It costs about 0.2 s a fit.
    A fit it pulls apart (its plain nearest-point Chamfer term ending over 1.05 times where it
    stood at ``coverage_facing_start``: ball -> vase, whose inside is reached through a narrow
    neck, at 6 of 12 seeds) goes back there and on as if it had been off
    (``FitResult.facing_fallback``; ball -> vase 0.0102 -> 0.0075 on average over those seeds)."""

    coverage_sheets: bool = True
    """For ``coverage_facing``, tell a sheet from a solid's surface: on a body of the target
    that the whole surface winds around by less than 0.4 (the median generalized winding
    number at its points; 1/2 on a closed surface or a scan with small holes, near 0 on a
    relief or a face scan, 0.36 on a bowl of 60 % of a sphere with no thickness), either side
    is outside, and every other target point there takes the reversed normal, so the source
    covers both sides; a nearly closed body wound inward is turned. Measured: a ball fitted
    to a bowl sheet wound outward 0.0171 / 0.0172 -> 0.0024 / 0.0026 (seeds 0 / 1), others
    as before (benchmarks/RESULTS.md, sixteenth session). Off: every normal as the target's
    faces are wound."""

    coverage_facing_start: int = 100
    """The first iteration of ``coverage_facing`` (the first refresh of the last step's
    normals falls on the next ``frame_area_every`` boundary). From the first iteration, a ball
    was pulled every way at once by the target's inner walls and wandered in some fits
    (ball -> vase 0.0122 / 0.0169 and ball -> mug 0.0204 at three of eight seeds, against 0.0085
    without the term); from iteration 100, once plain Chamfer has laid out the outside, the
    inside is carved from there (15 of 16 fits of four such pairs good, ball -> vase at one seed
    0.0130)."""

    pace_weight: float = 0.03
    """Weight of the pacing term (see ``losses.pace``): every intermediate frame's points
    ``t / T`` of their final distance from the source, so the frames are spaced evenly along
    the way instead of leaving most of the change to the last steps. Not in the paper; 0
    leaves the pace to the fit. On the 12 benchmark pairs (benchmarks/RESULTS.md, thirteenth
    session) the worst lag of a frame behind an even pace, averaged over the pairs, went
    0.17 -> 0.04-0.05 at 0.03, with the same closeness (mean Chamfer 0.0080 / 0.0076 ->
    0.0081 / 0.0077 at seeds 0 / 2) and as many frames keeping the source's triangles (85 /
    84 of 96 at seed 0); 0.1 evens the frames further (0.02) at a cost in closeness (the
    README pair 0.0102-0.0105 at seeds 0 and 1 against 0.0077-0.0078). It costs about
    0.36 ms an iteration (0.15 s of a 400-iteration fit)."""

    frame_area_share: float = 0.35
    """Fraction of each iteration's source samples drawn by their faces' area on the last
    step's surface (the surface the Chamfer metric samples) instead of on the source, from
    iteration ``frame_area_start`` on: a region the flow stretches (a web across a gap the
    source cannot close, a wing grown into a chair's seat) then counts in the fit as much as
    in the result. 0 draws by source area only. Measured on the 12 benchmark pairs, three
    seeds (benchmarks/RESULTS.md, eleventh session): mean Chamfer 0.0081 -> 0.0077, pairs
    over 0.01 10 -> 7 of 36, frames crossing themselves before repair 87 -> 71 of 288."""

    frame_area_every: int = 25
    """Iterations between updates of the last step's face areas for ``frame_area_share``
    (the flow applied without gradients to the source's vertices, or to a fixed panel of
    its faces for a large source, so the cost does not grow with the vertex count)."""

    frame_area_start: int = 100
    """The first iteration that may draw by the last step's areas (the first update falls on
    the next ``frame_area_every`` boundary). From the first iteration, the fit came as close
    but folded more where the last frame takes the target's details: 3 of 96 more frames
    had to be rebuilt (the README pair's last among them)."""

    terms_in_written_frames: bool = True
    """Measure the neighbourhood, folding and area terms on the frames as ``blend`` writes
    them. With ``align_boxes`` the fit runs on the source stretched per axis onto the
    target's box, and frame t undoes the fraction ``1 - t/T`` of that stretch; a per-axis
    scaling changes faces' areas and angles by their orientation (areas by up to 6.5x
    between faces for the README pair's stretch), which the terms did not see when they
    watched the stretched states. Off: the stretched states, as before the eighth session."""

    chamfer_target: str = "pool"
    """``pool``: source points are matched against the whole ``target_pool`` (KD-tree built
    once) and a fresh ``target_points`` sample pulls back; ``subset``: both halves use only
    the fresh sample. Measured (3 seeds): ``pool`` fits closer (mean Chamfer 0.0102 vs 0.0115)
    with fewer flipped faces (2.2 % vs 3.3 %), but on airplane/vase -> chair left 27 of 48
    frames self-intersecting against 12, so more frames are rebuilt by the repair stage."""

    neighbourhood_on: str = "every_step"
    """``final``: the paper's term, source edges vs the last step's; ``every_step``: the
    same term between consecutive steps, averaged, so no single step stretches much."""

    lr_schedule: str = "cosine"
    """``plateau``: halve the rate when the loss stops improving, stop after
    ``max_plateaus``; ``cosine``: decay from ``lr`` to ``lr * lr_floor`` over ``iterations``."""

    lr_floor: float = 0.02
    """Final learning rate of the cosine schedule, as a fraction of ``lr``."""

    grad_clip: float = 5.0
    """Each iteration's gradient is scaled down to at most this many times the running
    average of its norm (:class:`~sculpt_cli.model.optim.RelativeGradClip`); 0 = off. A
    source much thinner than its target (a needle into a ball: box-stretched 8x across its
    axis) drew batches whose gradient was 20-110 times the average, and the first ones sent
    Adam's moves far past the learning rate: at seed 0 the fit went from a Chamfer term of
    0.14 to 0.22 and stopped at 81 of 400 iterations, a last frame of Chamfer 0.107 against
    naive 0.0075, every frame turned inside out and rebuilt (94 s); clipped at 5x, 0.0018 in
    400 (needle -> chair 0.094 -> 0.013, at seed 4 needle -> ball 0.028 -> 0.0017; 8 or less
    worked, 10 did not). Of the 12 benchmark pairs it touched two (chair -> airplane once, at
    5.1x, the same Chamfer; airplane_1k -> mug 0.0080 -> 0.0086, seeds 1 and 2 0.0088 ->
    0.0087 and 0.0081 -> 0.0086); the other ten fits are bit for bit the same. ``sculpt
    train`` clips its steps (each over a batch of pairs) the same way, its checkpoints keeping
    the average for a resume."""

    patience: int = 80
    """Iterations without a 1 % improvement of the smoothed loss that count as a plateau.
    With the cosine schedule a plateau ends the fit; with ``plateau`` it halves the rate."""

    max_plateaus: int = 3
    """Stop after this many plateaus (the learning rate is halved at each)."""

    seed: int = 0
    """Seed for every random draw (torch and numpy); the same seed gives the same files."""

    device: str = "cpu"
    """Torch device: ``cpu``, ``cuda``, ``cuda:1``, ... or ``auto`` (CUDA when available)."""

    threads: int = 0
    """CPU threads torch may use; 0 = ``OMP_NUM_THREADS`` where set, otherwise 1. Measured on
    2 cores (torch 2.13): alone, one thread's fits took 3-4 % longer than two threads', but
    while other work kept the cores busy two threads spun waiting for each other, 138-218 ms
    an iteration against 22-33 ms on one (12 ms idle); before the twenty-first session the
    default was one per core, at most 4. Results are reproducible for one thread count, which
    ``blend.json`` records."""

    @property
    def encoder_point_count(self) -> int:
        """How many target points ``E`` reads: ``encoder_points``, or ``target_points`` for 0."""
        return self.encoder_points or self.target_points

    def validate(self) -> "FitConfig":
        """Raise :class:`UsageError` for values that cannot work; return self."""
        positive = ["steps", "hidden", "layers", "code_dim", "batch_points", "target_points",
                    "target_pool", "patience"]
        for name in positive:
            if getattr(self, name) < 1:
                raise UsageError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        if self.threads < 0:
            raise UsageError(f"--threads must be >= 0, got {self.threads}")
        if self.iterations < 0:
            raise UsageError(f"--iterations must be >= 0, got {self.iterations}")
        if self.steps > 256:
            raise UsageError(f"--steps {self.steps}: at most 256 steps are supported")
        if not self.lr > 0:
            raise UsageError(f"--lr must be positive, got {self.lr}")
        for name in ("neighbourhood_weight", "chamfer_weight", "fold_weight", "area_weight", "coverage_weight",
                     "pace_weight", "coverage_facing",
                     "lr", "lr_floor", "input_scale", "input_scale_last", "encoder_input_scale",
                     "fold_margin", "area_factor", "grad_clip", "volume_weight", "volume_floor"):
            if not math.isfinite(getattr(self, name)):
                raise UsageError(f"--{name.replace('_', '-')} must be a finite number, got {getattr(self, name)}")
        if self.seed < 0:
            raise UsageError(f"--seed must be >= 0, got {self.seed}")
        if self.grad_clip < 0:
            raise UsageError(f"grad_clip must be >= 0 (0 = off), got {self.grad_clip}")
        for name in ("batch_edges", "batch_faces", "neighbourhood_weight", "chamfer_weight", "fold_weight",
                     "area_weight", "pace_weight", "coverage_facing", "volume_weight"):
            if getattr(self, name) < 0:
                raise UsageError(f"--{name.replace('_', '-')}: loss weights and batch sizes cannot be negative, "
                                 f"got {getattr(self, name)}")
        if self.chamfer_target not in ("subset", "pool"):
            raise UsageError(f"chamfer_target {self.chamfer_target!r}: expected 'subset' or 'pool'")
        if self.lr_schedule not in ("plateau", "cosine"):
            raise UsageError(f"lr_schedule {self.lr_schedule!r}: expected 'plateau' or 'cosine'")
        if self.chamfer_form not in ("squared", "l1"):
            raise UsageError(f"chamfer_form {self.chamfer_form!r}: expected 'squared' or 'l1'")
        if self.neighbourhood_on not in ("final", "every_step"):
            raise UsageError(f"neighbourhood_on {self.neighbourhood_on!r}: expected 'final' or 'every_step'")
        if not -1.0 <= self.fold_margin <= 1.0:
            raise UsageError(f"fold_margin must be a cosine in [-1, 1], got {self.fold_margin}")
        if not self.area_factor >= 1.0:
            raise UsageError(f"area_factor must be >= 1, got {self.area_factor}")
        if not 0.0 < self.volume_floor <= 1.0:
            raise UsageError(f"volume_floor must be in (0, 1], got {self.volume_floor}")
        if self.activation not in ("tanh", "silu"):
            raise UsageError(f"activation {self.activation!r}: expected 'tanh' or 'silu'")
        if not (self.input_scale > 0 and self.input_scale_last >= 0):
            raise UsageError(f"input_scale must be > 0 and input_scale_last >= 0, got "
                             f"{self.input_scale} and {self.input_scale_last}")
        if self.encoder_points < 0:
            raise UsageError(f"encoder_points must be >= 0, got {self.encoder_points}")
        if not 0.0 <= self.frame_area_share <= 1.0:
            raise UsageError(f"frame_area_share must be in [0, 1], got {self.frame_area_share}")
        if self.frame_area_start < 0:
            raise UsageError(f"frame_area_start must be >= 0, got {self.frame_area_start}")
        if self.frame_area_every < 1:
            raise UsageError(f"frame_area_every must be at least 1, got {self.frame_area_every}")
        if self.target_points > self.target_pool:
            raise UsageError("target_points cannot exceed target_pool")
        return self


def train_fit_defaults(**overrides) -> FitConfig:
    """The :class:`FitConfig` of training across a collection (``sculpt train``,
    ``TrainConfig``): the per-pair defaults but for what learning many shapes needs, measured
    in models/README.md: 3,000 iterations at a peak rate of 2e-3, the encoder seeing
    coordinates x20 and all ``target_points``, and every step seeing the source's code too
    (every step's coordinates x10, source samples by source area only, no pacing term and the
    coverage half from the samples only: the per-pair fit's rising factors, frame-area draws,
    pacing, coverage from every mapped point and facing-aware coverage were measured on
    per-pair fits only)."""
    values = {"iterations": 3000, "lr": 2e-3, "encode_source": True, "encoder_input_scale": 20.0,
              "encoder_points": 0, "input_scale_last": 0.0,  # the bundled model's, not re-measured
              "frame_area_share": 0.0, "pace_weight": 0.0, "coverage_from_all": False, "coverage_facing": 0.0}
    return FitConfig(**{**values, **overrides})


#: The smallest part size accepted, mm: below it no printer resolves the shape, and the
#: value is more likely metres or centimetres typed for millimetres.
MIN_SIZE_MM = 1.0


def check_size_mm(size_mm: float) -> float:
    """A part size in millimetres: finite and at least :data:`MIN_SIZE_MM`, or :class:`UsageError`."""
    if not 0 < size_mm < math.inf:
        raise UsageError(f"--size must be positive millimetres, got {size_mm}")
    if size_mm < MIN_SIZE_MM:
        raise UsageError(f"--size is the longest extent in millimetres: {size_mm:g} mm is smaller than any "
                         f"printer resolves (at least {MIN_SIZE_MM:g} mm; 10 cm is --size 100)")
    return size_mm


@dataclass
class ExportConfig:
    """How each frame becomes a file for a slicer."""

    size_mm: float = 100.0
    """Longest extent of every written part, in millimetres; parts rest on z = 0."""

    same_scale: bool = False
    """Scale every frame of a blend by one factor, the one that gives the largest frame a
    longest extent of ``size_mm``, so the frames keep their sizes relative to each other (a
    series printed to stand side by side). Off, each frame is scaled to ``size_mm`` on its
    own (the README pair's frames differ by up to 24 % in longest extent)."""

    faces: int = 50_000
    """Simplify frames with more triangles than this (fast-simplification)."""

    min_wall_mm: float = 1.0
    """Frames that must be rebuilt (self-intersecting folds) are pushed out by half this, so
    folds thinner than it print as walls this thick instead of vanishing."""

    format: str = "stl"
    """Output format: ``stl`` (binary), ``obj``, ``ply`` or ``3mf``."""

    force: bool = False
    """Overwrite existing output files; without it sculpt refuses."""

    workers: int = 0
    """Frames repaired and written at once (threads); 0 = one per CPU core, at most 8.
    The output does not depend on it: each frame's repair is deterministic on its own."""

    def validate(self) -> "ExportConfig":
        from .geometry.io import check_format

        check_size_mm(self.size_mm)
        if not 0 <= self.min_wall_mm < math.inf:
            raise UsageError(f"--min-wall must be >= 0 mm, got {self.min_wall_mm}")
        if self.faces < 4:
            raise UsageError(f"--faces must be at least 4, got {self.faces}")
        if self.workers < 0:
            raise UsageError(f"workers must be >= 0 (0 = one per CPU core), got {self.workers}")
        self.format = check_format(self.format)
        return self


@dataclass
class BlendConfig:
    """Everything ``sculpt blend`` needs besides the two input files."""

    fit: FitConfig = field(default_factory=FitConfig)
    """The model and its per-pair fit."""

    export: ExportConfig = field(default_factory=ExportConfig)
    """Size, simplification and file format of the written frames."""

    max_faces: int = 2_000_000
    """Refuse input meshes with more triangles than this."""

    align_boxes: bool = True
    """Fit with the source stretched per axis onto the target's bounding box, undoing the
    stretch gradually over the frames (a head start for the flow; see ``pipeline.blend``)."""

    refit_volume_weight: float = 1.0
    """Where a per-pair fit's last frame encloses under a tenth of the target's volume (both
    closed; ``pipeline.blend.INSIDE_OUT_VOLUME``), it lies on the target's surface in layers,
    part of it inside out (a thin seat, a cup's wall or a tetrahedron's face folded onto the
    rest and wrapped round a ball); fit once more with ``FitConfig.volume_weight`` at this,
    and write that fit if its last frame encloses over twice as much and its Chamfer distance
    is at most 1.5x the first's or within the 0.01 bound. Measured (twenty-eighth session,
    last frame's share of the target's volume, Chamfer): chair -> ball 2 % -> 99 %, 0.0023 ->
    0.0020; airplane -> ball 1 % -> 99 %, 0.0034 -> 0.0016; mug, vase, bowl, torus knot ->
    ball 1-6 % -> 98-102 %; a corner tetrahedron -> ball 2 % -> 100 %, no frame crossing
    itself (was 2,102 pairs); a flat plate -> airplane 0 % -> 90 %, 0.0123 -> 0.0046 (seed 0;
    at seed 1 chair, vase, airplane, bowl, knot, tetrahedron -> ball 1.5-4.6 % -> 98-102 %,
    mug -> ball 2 % -> 89 % at 0.0051). A washer or
    ring (a hole through it) -> ball encloses more refitted but fits worse (0.0064 -> 0.0137 on
    the quick estimate that ranks ``--tries``): the first is written. It costs a second fit,
    only there: no benchmark pair's last frame is under a third of its target's volume. 0: no
    second fit."""

    far_refit: int = 3
    """Where a per-pair fit's last frame ends over the 0.01 Chamfer bound from the target (as
    ``blend.json``'s ``final_chamfer`` measures it, asked where the quick estimate that ranks
    ``tries`` reads over; with ``tries``, the closest try's), fit once more from scratch, the
    same seed and terms, with this many times ``fit.iterations`` under the same cosine
    schedule, and write whichever ends closer on that measure. The fit is bound by its iterations where
    the shapes differ most: chair -> torus knot 0.0113 at 400 iterations, 0.0107 at 800,
    0.0089-0.0095 at 1,200 (seeds 0-2); mug -> torus knot 0.0108 -> 0.0076-0.0092; downloaded
    pairs at 1,200: a CAD cube with a hole -> a sculpture 0.0145 -> 0.0117, frog -> printer
    part 0.0114 -> 0.0089, the Stanford bunny -> a shelf of solids 0.0130 -> 0.0098, shark ->
    ship 0.0121 -> 0.0091 (twenty-ninth session). Going on from the first fit instead (Adam
    afresh, 400 or 800 more iterations at a lower rate) came out farther (0.0102, 0.0097) for
    the same time. It costs this factor's fits more, only there: the README pair (0.0069) and
    10 of the 12 benchmark pairs end within the bound. 0 = no second fit; otherwise at least 2."""

    fold_retries: int = 1
    """Where a middle frame of the written fit folds (1 % or more of its faces turned over since
    the previous frame, or grown or shrunk tenfold since the source: the blend issue's bound),
    fit the pair again with up to this many further seeds (after those ``tries`` used), each as
    the first was (``far_refit`` included), stopping at one that does not fold, and write the
    least folded whose Chamfer distance is within 0.01 or 1.5x the first's. Measured
    (twenty-ninth session): a 12-triangle CAD cube made into the vase folds at seed 0 (3.5 % of
    frame 5's faces turned over, the frames overshooting the vase by a fifth and coming back,
    progress lag 0.60), not at seeds 1 and 2 (0-0.1 %, lag 0.04-0.05); nine more low-poly solids
    into the examples, the 12 benchmark pairs (at most 0.27 %) and the 27 downloaded blends (at
    most 0.13 %) never fold, so they fit once. 0 = never."""

    model: str | None = None
    """A checkpoint from ``sculpt train``: blend zero-shot with it (or fine-tune, below)."""

    refine: int = 0
    """With ``model``: fine-tune this many iterations on the pair, starting from it."""

    baseline: bool = True
    """Also measure naive straight-line interpolation on the same pair, for the report."""

    tries: int = 1
    """Fit the pair this many times, with seeds ``fit.seed``, ``fit.seed + 1``, ..., and keep
    the fit whose last frame is closest to the target (the final Chamfer distance, on 4,000
    samples each way against 50,000). A fit settles in different places from seed to seed
    (vase -> mug: 0.0042 to 0.0101 over seeds 0-3, the handle a bulge, a spike or absent);
    each try costs one fit (and the closest, if over 0.01, one longer fit: ``far_refit``). 1 = one
    fit with ``fit.seed``."""

    min_source_faces: int = 4000
    """A source with fewer triangles is refined first: manifold3d splits every edge longer
    than the length that gives about this many (the surface itself does not change), so
    a low-poly part (a CAD cube has 12 triangles) has the vertices to take the target's
    shape. Its frames reuse the refined triangles. 0 = never refine."""

    long_edges: float = 1.5
    """A source of ``min_source_faces`` or more triangles that holds much of its area (45 %,
    :data:`~sculpt_cli.pipeline.blend.LONG_EDGE_SHARE`) in triangles with edges longer than
    this many times the edge of an even ``min_source_faces``-triangle mesh of its area has
    those edges split first (on its own surface, as ``min_source_faces`` does): a large
    triangle stays flat in every frame however the flow bends round it, and many of them
    hold the fit back (CAD exports, decimated print files). 0 = never."""

    def validate(self) -> "BlendConfig":
        self.fit.validate()
        self.export.validate()
        if self.tries < 1:
            raise UsageError(f"--tries must be at least 1, got {self.tries}")
        if self.tries > 1 and self.model and self.refine <= 0:
            raise UsageError("--tries needs a fit: a trained --model used zero-shot gives the same frames "
                             "every time (add --refine N to fine-tune it on the pair)")
        if self.long_edges < 0 or 0 < self.long_edges < 1:
            raise UsageError(f"--long-edges must be 0 (never) or at least 1, got {self.long_edges}")
        if self.min_source_faces < 0:
            raise UsageError(f"--min-source-faces must be >= 0, got {self.min_source_faces}")
        if self.refine < 0:
            raise UsageError(f"--refine must be >= 0, got {self.refine}")
        if self.refine and not self.model:
            raise UsageError("--refine needs --model (a checkpoint to start from)")
        if not self.model and self.fit.iterations == 0:
            raise UsageError("--iterations 0 fits nothing: every frame would be the source, only stretched "
                             "towards the target's box (give at least 1, or --model to blend with a trained model)")
        if self.max_faces < 1:
            raise UsageError(f"--max-faces must be at least 1, got {self.max_faces}")
        if self.fold_retries < 0:
            raise UsageError(f"--fold-retries must be >= 0 (0 = never), got {self.fold_retries}")
        if self.far_refit < 0 or self.far_refit == 1:
            raise UsageError(f"--far-refit must be 0 (no second fit) or at least 2 (times --iterations), "
                             f"got {self.far_refit}")
        if not (math.isfinite(self.refit_volume_weight) and self.refit_volume_weight >= 0):
            raise UsageError(f"refit_volume_weight must be a finite number >= 0 (0 = no refit), "
                             f"got {self.refit_volume_weight}")
        return self

    def as_dict(self) -> dict:
        """Plain nested dict, for ``blend.json``."""
        return asdict(self)


def field_docs(cls) -> dict[str, str]:
    """``{field: docstring}`` for a config dataclass, read from its source."""
    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    docs: dict[str, str] = {}
    body = tree.body[0].body  # type: ignore[attr-defined]
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(
            getattr(nxt, "value", None), ast.Constant
        ):
            docs[node.target.id] = " ".join(str(nxt.value.value).split())  # type: ignore[attr-defined]
    assert set(docs) <= {f.name for f in fields(cls)}
    return docs
