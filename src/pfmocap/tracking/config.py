"""The tracker's configuration: one frozen dataclass tree, defaults here and in the stage configs.

``pfmocap track --config FILE.toml`` overrides any subset, e.g.::

    strategy = "hierarchical"
    budget = 8000            # score evaluations per frame

    [likelihood]
    scale = 2

    [hierarchical]
    torso_layers = 4

The resolved tree is written to ``OUT/run.toml`` by every run.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import ClassVar, Literal

from pfmocap.body.shape import N_SIZE_COEFFS
from pfmocap.errors import ConfigError
from pfmocap.observe.appearance import AppearanceConfig
from pfmocap.observe.segment import SegmentConfig
from pfmocap.observe.silhouette import LikelihoodConfig
from pfmocap.sampling.strategies import (
    DEFAULT_BUDGET,
    ApfConfig,
    HierarchicalConfig,
    PsConfig,
    SirConfig,
    make_strategy,
)


@dataclass(frozen=True)
class InitConfig:
    """How the first frame is found.

    ``passes``: extra sampling passes on the first frame (with the root translation std
    widened to ``root_sigma_m`` and rotations widened by ``rot_sigma_scale``) so that a
    start 0.3-0.5 m off still locks on. ``spread_m``: initial particle spread of the root.
    ``anchor_weight``, ``anchor_free_m``: the first frame's posture prior from init_joints.csv
    (:class:`pfmocap.tracking.scoring.PostureAnchor`: joints relative to the pelvis more than
    ``anchor_free_m`` from the clicked ones cost ``anchor_weight`` x the foreground area per
    metre beyond); ``anchor_weight = 0`` scores the first frame on silhouettes alone.

    Where the approximate joints come from (``source``): ``auto`` = ``init_joints.csv`` when the
    session has one, else the person detector; ``file`` = ``init_joints.csv`` only; ``detector``
    = always the detector (2D landmarks of every camera triangulated with outlier rejection,
    :class:`pfmocap.tracking.initialize.DetectedJoints`). With the detector the body size is
    measured on ``size_frames`` frames spread over the tracked range (or on a static trial,
    ``pfmocap track --size-from``), not on the first frame alone. ``threshold_px``: the
    triangulation's inlier reprojection threshold; ``min_confidence``: landmarks below this
    detector visibility are not used.
    """

    passes: int = 6
    root_sigma_m: float = 0.12
    rot_sigma_scale: float = 3.0
    spread_m: float = 0.05
    anchor_weight: float = 1.0
    anchor_free_m: float = 0.12
    source: Literal["auto", "file", "detector"] = "auto"
    size_frames: int = 20
    threshold_px: float = 20.0
    min_confidence: float = 0.5

    def __post_init__(self):
        if self.passes < 1:
            raise ConfigError(f"init.passes must be >= 1 (the first frame needs a sampling pass), got {self.passes}")
        if self.root_sigma_m < 0 or self.spread_m < 0 or self.rot_sigma_scale <= 0:
            raise ConfigError("init: root_sigma_m, spread_m must be >= 0, rot_sigma_scale > 0")
        if self.anchor_weight < 0 or self.anchor_free_m < 0:
            raise ConfigError("init: anchor_weight and anchor_free_m must be >= 0")
        if self.source not in ("auto", "file", "detector"):
            raise ConfigError(f"init.source must be auto, file or detector, got {self.source!r}")
        if self.size_frames < 1 or not self.threshold_px > 0 or not 0.0 <= self.min_confidence <= 1.0:
            raise ConfigError("init: size_frames >= 1, threshold_px > 0, 0 <= min_confidence <= 1")


@dataclass(frozen=True)
class HealthConfig:
    """Per-frame health of the track, tracking-loss detection and re-initialization.

    Two measures per frame (both in diagnostics.csv, :mod:`pfmocap.tracking.health`):
    ``silhouette_ratio`` = the estimate's silhouette XOR error / the foreground area, and, when
    the person detector runs (automatic start, or ``landmarks = "on"``), ``landmark_ratio`` =
    the median reprojection distance of the estimate's joints to the detected 2D joints /
    the person's height in the image. A frame is *lost* when ``silhouette_ratio >
    max_silhouette_ratio`` or ``landmark_ratio > max_landmark_ratio``; with ``reinit`` (and
    the detector's joints of that frame) the frame is re-initialized from its landmarks (the
    first frame's fit + widened passes), at most once every ``cooldown`` frames, and the
    re-initialized estimate is kept when it is healthier.

    ``landmarks``: ``auto`` = the landmark measure when the detector gives the start;
    ``on`` / ``off`` force it.

    ``other_person_ratio``: a single-person detector may follow another person in some views (a
    bystander nearer the camera). While the silhouette measure is healthy, a camera whose
    detected joints lie farther than this (median distance / the person's image height) from the
    estimate is taken as another person: its landmarks are not used for that frame (landmark
    measure, keypoint term, re-initialization), logged. ``0``: every detection is the subject.
    """

    max_silhouette_ratio: float = 0.8
    max_landmark_ratio: float = 0.08
    reinit: bool = True
    cooldown: int = 5
    landmarks: Literal["auto", "on", "off"] = "auto"
    other_person_ratio: float = 0.25

    def __post_init__(self):
        if not self.max_silhouette_ratio > 0 or not self.max_landmark_ratio > 0 or self.cooldown < 0:
            raise ConfigError("health: max_silhouette_ratio, max_landmark_ratio > 0, cooldown >= 0")
        if self.other_person_ratio < 0:
            raise ConfigError("health: other_person_ratio >= 0 (0: every detection is the subject)")
        if self.landmarks not in ("auto", "on", "off"):
            raise ConfigError(f"health.landmarks must be auto, on or off, got {self.landmarks!r}")


#: Size coefficients the silhouettes are searched for by default (:mod:`pfmocap.body.shape`), in
#: search order: thigh, shank, trunk, ankle height (the leg and trunk lengths and the sole that
#: the outline shows), arm length (where the hand ends) and upper arm (where a swinging arm
#: bends). Not searched (the joints' value is kept): the girths, the forearm and hand, the
#: shoulder and hip width and the shoulder drop (joint centres inside the outline: on the
#: humaneva-walk benchmark the search widened them away from the true joints), and the neck +
#: head (the neck base lies inside the torso outline: a longer head fits the head top and moves
#: the thorax joint down).
SILHOUETTE_MODES: tuple[int, ...] = (5, 6, 9, 13, 2, 7)


@dataclass(frozen=True)
class SizeConfig:
    """Body proportions from the silhouettes of the first frames (:mod:`pfmocap.tracking.sizing`).

    ``frames``: frames of the window the size is scored on (0: the size from the joints alone;
    on the humaneva-walk benchmark 3 frames took the mean error from 48 to 33 mm, see README);
    ``span``: the window is spread over the first ``span`` frames (tracked first at
    ``track_budget`` evaluations per frame, without output); ``min_run``: runs of fewer frames
    keep the joints' size. The joints' size is as wrong in a short run as in a long one, so the
    search runs wherever its window fits: ``min_run`` = the default ``span`` (24 frames, what the
    search tracks first); a shorter run (a quick look at a few frames) would cost less than the
    search. The search's cost does not grow with the run: on the 40-frame kitchens of ``bench
    layers`` (budget 1,000) 15-17 s on top of 8-9 s of tracking, where it took the full model from
    46.7 / 55.6 to 42.6 / 49.6 mm (reach / busy, 5 seeds; README); ``sweeps``: passes
    over ``modes`` (a parabola through the cost at the current value and +-``step`` prior stds
    per mode), the step halved after each; ``budget``: evaluations of
    the local pose search per frame and candidate size; ``scale``: mask downsampling of the
    search (1, 2, 4); ``prior_weight``: the anthropometric prior's pixels per unit coefficient
    squared, as a fraction of the window's foreground pixels |F & B|. ``when``: ``always``
    (default) searches after any joints' size; ``one_frame`` only when it came from one frame
    (``init_joints.csv``: 3 cm noise leaves the proportions at the population mean), keeping a
    size measured on several frames of the detector's joints (the automatic start, a static
    trial). Those are measured with the detector's joint definitions, which differ from the
    model's systematically (its hips), so the silhouettes still correct them: humaneva-walk 30
    frames, automatic start, seeds 0-2: 33.4 mm with ``one_frame``, 31.2 with ``always``
    (init_joints.csv 26.2); the Pose2Sim demo's balancing trial (static-trial size) unchanged
    within a seed (README, "Tracking your own recording").
    """

    frames: int = 3
    span: int = 24
    min_run: int = 24
    track_budget: int = 2000
    sweeps: int = 2
    step: float = 1.5
    budget: int = 800
    scale: int = 2
    prior_weight: float = 0.0005
    modes: tuple[int, ...] = SILHOUETTE_MODES
    when: Literal["one_frame", "always"] = "always"

    def __post_init__(self):
        object.__setattr__(self, "modes", tuple(int(m) for m in self.modes))
        if self.when not in ("one_frame", "always"):
            raise ConfigError(f"size.when must be one_frame or always, got {self.when!r}")
        if self.frames < 0 or self.span < 1 or self.sweeps < 0 or self.step <= 0 or self.min_run < 0:
            raise ConfigError("size: frames, sweeps and min_run must be >= 0, span >= 1, step > 0")
        if self.budget < 100 or self.track_budget < 100:
            raise ConfigError(f"size: budget and track_budget must be >= 100, got {self.budget}, "
                              f"{self.track_budget}")
        if self.scale not in (1, 2, 4):
            raise ConfigError(f"size.scale must be 1, 2 or 4, got {self.scale}")
        if self.prior_weight < 0:
            raise ConfigError(f"size.prior_weight must be >= 0, got {self.prior_weight}")
        if any(not 0 <= m < N_SIZE_COEFFS for m in self.modes):
            raise ConfigError(f"size.modes must be size coefficients 0..{N_SIZE_COEFFS - 1}, got {self.modes}")


#: ``KeypointConfig.weight = "auto"`` with the person detector's start (no init_joints.csv): the
#: keypoint term's weight (README, "Tracking your own recording": on the Pose2Sim demo's balancing
#: trial silhouettes only 58.0 / 42.5 mm vs 54.0 / 37.4 with 10 at budget 1500, mean /
#: offset-corrected; humaneva-walk's automatic start, 20 frames, seeds 0-2: 31.7 / 11.3 mm with 0,
#: 31.5 / 8.8 with 10). With init_joints.csv "auto" is 0 (on the walk 28.3 / 10.0 with 0, 28.7 / 9.6
#: with 10: no gain; with a bystander in view the term cost 20 mm, README benchmarks).
AUTO_KEYPOINT_WEIGHT = 10.0


@dataclass(frozen=True)
class KeypointConfig:
    """The keypoint term of the likelihood (:class:`pfmocap.tracking.scoring.KeypointTerm`).

    ``weight``: 0 = silhouettes alone; ``"auto"`` (default): :data:`AUTO_KEYPOINT_WEIGHT` when
    the person detector gives the start (no ``init_joints.csv``), 0 when ``init_joints.csv``
    does (:meth:`resolved`, when the tracker starts; run.toml records the number).
    ``combine = "add"``: the mean 2D joint distance (relative to the person's image height) costs ``weight`` x the foreground area, added to
    the silhouette error; ``combine = "terms"``: the distance is a second error term of the
    paper's eq. 2 weighting (each term min-max normalized over the particle set), with term
    weights ``(1, weight)`` for (silhouettes, keypoints). ``cap``: per-joint distance cap
    (relative), what a wrong detection can cost at most. ``head``: the head joint counts too
    (the detector's head top is extrapolated from the ears and shoulders). Needs the person
    detector (the automatic start, or ``health.landmarks = "on"``). With the colour term
    (``observation`` ``appearance`` / ``full``) ``add`` joins e_S and ``terms`` is a third term
    weighed ``alpha x weight``.
    """

    weight: float | str = "auto"
    cap: float = 0.1
    combine: str = "add"
    head: bool = False

    def __post_init__(self):
        if self.weight == "auto":
            pass
        elif isinstance(self.weight, (bool, str)) or not self.weight >= 0:
            raise ConfigError(f"keypoints.weight: a number >= 0 or \"auto\", got {self.weight!r}")
        if not self.cap > 0:
            raise ConfigError(f"keypoints.cap: must be > 0, got {self.cap!r}")
        if self.combine not in ("add", "terms"):
            raise ConfigError(f"keypoints.combine must be 'add' or 'terms', got {self.combine!r}")

    def resolved(self, detector_start: bool) -> KeypointConfig:
        """This config with ``weight = "auto"`` replaced by :data:`AUTO_KEYPOINT_WEIGHT` when the
        detector gives the start (``detector_start``), else by 0."""
        if self.weight != "auto":
            return self
        return replace(self, weight=AUTO_KEYPOINT_WEIGHT if detector_start else 0.0)


@dataclass(frozen=True)
class OutputConfig:
    """What the tracker writes beside joints.csv / pose.csv / motion.bvh / run.toml.

    ``overlay_every``: write a silhouette overlay of every camera each N frames (0: only the
    last frame). ``overlays``: write overlays at all. ``filter_hz``: at the end of ``pfmocap
    track`` (and ``pfmocap batch``) also write ``joints_filtered.csv`` / ``.trc`` / ``.c3d``,
    the joints low-passed at this cut-off (``pfmocap.export.filtering``: zero-phase
    Butterworth, as ``pfmocap filter``); the raw files stay as tracked; 0: off. 6 Hz (Pose2Sim's
    default) lowered the error on the Pose2Sim demo's balancing trial (47.9 / 34.2 -> 47.3 /
    33.3 mm, mean / offset-corrected) and on humaneva-walk (32.2 / 10.4 -> 31.9 / 9.5 mm, 6 runs);
    3 Hz hurt the walk (README, "Tracking your own recording").
    """

    overlays: bool = True
    overlay_every: int = 0
    filter_hz: float = 6.0

    def __post_init__(self):
        if self.overlay_every < 0:
            raise ConfigError("output.overlay_every must be >= 0")
        if not self.filter_hz >= 0:
            raise ConfigError(f"output.filter_hz must be >= 0 (0: off), got {self.filter_hz}")


@dataclass(frozen=True)
class EngineConfig:
    """How the likelihood is computed (speed; ``device`` and ``incremental`` never change a result).

    ``device``: ``cpu`` (numba kernels) or ``cuda`` (numba-cuda kernels, the same integer
    errors; needs a CUDA GPU). ``incremental``: in layers that move only some body parts (the
    sampler's ``moving`` hint), render the other parts once per group of poses that share
    them, exactly (used when the groups number at most
    ``max_group_fraction`` of the poses; measured on a 143-pose layer of 4 cameras, 1 thread:
    1.8-2.3x faster than the full render at 45 groups, 1.3x at 79 groups). ``base_cache``: in
    those layers, when the moving DOFs lie in one limb group, the parts outside it (torso, other
    limb groups: the hierarchical sampler keeps them through the group's pipelines) are rendered
    once per distinct value of their DOFs per frame and their bit rows kept (exact; with
    ``incremental`` only; both the silhouette and the appearance score).
    ``torso_scale``: layers that move only torso DOFs (the hierarchical torso stage, ``ps``'s
    torso partitions) are scored on masks downsampled by 1, 2 or 4 (coarse-to-fine; limbs and
    all-DOF layers stay at ``likelihood.scale``).
    ``torso_mesh``: the mesh those torso layers are scored with: ``full`` (the tracker's mesh)
    or ``low`` (``pfmocap.body.surface.build_mesh(detail="low")``: ~2/3 of the triangles, the
    rings' cross-section areas kept; an approximation: changes results). Measured with
    ``torso_scale = 2`` (``bench strategies``, humaneva-walk 40 frames, 3 seeds): 41.4 +- 2.6 vs
    41.0 +- 1.2 mm and no CPU saving per frame (the cost is per part row as much as per edge): off.
    ``prefetch``: while a frame is tracked, a background thread reads the next frame's masks
    (from the mask cache or ground truth; masks to be segmented are not) and, when the colour
    layers need them, its camera images (never changes a result: the same arrays; it pays
    where the tracker's serial Python leaves a core idle).
    """

    device: Literal["cpu", "cuda"] = "cpu"
    incremental: bool = True
    base_cache: bool = True
    max_group_fraction: float = 0.9
    torso_scale: int = 1
    torso_mesh: Literal["full", "low"] = "full"
    prefetch: bool = True

    def __post_init__(self):
        if self.device not in ("cpu", "cuda"):
            raise ConfigError(f"engine.device: must be 'cpu' or 'cuda', got {self.device!r}")
        if not 0.0 < self.max_group_fraction <= 1.0:
            raise ConfigError(f"engine.max_group_fraction: must be in (0, 1], got {self.max_group_fraction}")
        if self.torso_scale not in (1, 2, 4):
            raise ConfigError(f"engine.torso_scale: must be 1, 2 or 4, got {self.torso_scale}")
        if self.torso_mesh not in ("full", "low"):
            raise ConfigError(f"engine.torso_mesh: must be 'full' or 'low', got {self.torso_mesh!r}")


#: The hierarchical strategy as tuned on silhouettes (synthetic humaneva-walk, 40 frames; the
#: library defaults were tuned on a toy problem): a short covariance-scaled torso stage (the
#: paper's choice) leaves more particles for the limb pipelines. Measured: torso_layers 6 /
#: constant noise 42.6 mm, 3 / covariance 36.3 mm mean error (one seed; seeds differ by ~5 mm).
#: All four limb pipelines: without ``joint`` (whose particles hold 4-12 % of the merged weight)
#: the walk was not better on 5 seeds (34.0 +- 1.9 vs 33.4 +- 3.7 mm, the right elbow worse on
#: every seed: 60-63 vs 45-61 mm; observation static, README).
TRACKER_HIERARCHICAL = HierarchicalConfig(torso_layers=3, torso_variant="covariance", variant="covariance")

#: SIR as the strategy benchmark measured it: 10 rounds (800 particles each at 8,000 evaluations).
TRACKER_SIR = SirConfig(rounds=10)


@dataclass(frozen=True)
class TrackConfig:
    """Everything that determines a tracking run (with the session and the frame range).

    ``dof``: ``reduced`` (38 DOF) or ``full`` (51 DOF). ``strategy``: ``sir``, ``apf``, ``ps``
    or ``hierarchical``. ``budget``: score evaluations per frame, the one number strategies are
    compared by; the chosen strategy plans its particles per layer and its layers from it and
    its own table (``[hierarchical]`` ...: layer structure and noise, no budget), see
    :meth:`plan` (the first frame runs ``init.passes`` such steps). ``masks``: ``segment``
    (background subtraction, the real thing) or ``groundtruth`` (synthetic sessions only, for
    ablations). ``chunk``: poses scored per call of the likelihood kernel (bounds memory).
    ``observation``: the layers of the observation model, cumulative (paper secs. 3.3-3.4;
    :mod:`pfmocap.tracking.appearance`): ``shape`` (silhouettes, no blocking), ``static``
    (+ the occluders' blocking layer), ``appearance`` (+ the colour term of eq. 2, weights in
    ``[appearance]``), ``full`` (+ the implicit environment model, eqs. 5-7).
    """

    #: keys of older configurations and what replaced them (named by the unknown-key error)
    RENAMED: ClassVar[dict[str, str]] = {
        "particles": "budget = particles x layers (evaluations per frame; each strategy plans its "
                     "particles and layers from it)",
        "layers": "budget = particles x layers (apf: [apf] layers; sir: [sir] rounds)",
    }

    dof: Literal["full", "reduced"] = "reduced"
    strategy: Literal["sir", "apf", "ps", "hierarchical"] = "hierarchical"
    budget: int = DEFAULT_BUDGET
    seed: int = 0
    masks: Literal["segment", "groundtruth"] = "segment"
    chunk: int = 4096
    observation: Literal["shape", "static", "appearance", "full"] = "full"
    likelihood: LikelihoodConfig = field(default_factory=LikelihoodConfig)
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    init: InitConfig = field(default_factory=InitConfig)
    size: SizeConfig = field(default_factory=SizeConfig)
    health: HealthConfig = field(default_factory=HealthConfig)
    keypoints: KeypointConfig = field(default_factory=KeypointConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    sir: SirConfig = field(default_factory=lambda: TRACKER_SIR)
    apf: ApfConfig = field(default_factory=ApfConfig)
    ps: PsConfig = field(default_factory=PsConfig)
    hierarchical: HierarchicalConfig = field(default_factory=lambda: TRACKER_HIERARCHICAL)
    engine: EngineConfig = field(default_factory=EngineConfig)

    def __post_init__(self):
        if self.budget < 1 or self.chunk < 1:
            raise ConfigError(f"budget and chunk must be >= 1, got {self.budget}, {self.chunk}")
        if self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed}")
        self.build_strategy()  # a budget the strategy cannot plan with is refused here

    def build_strategy(self):
        """The chosen strategy with its table and this run's budget."""
        return make_strategy(self.strategy, getattr(self, self.strategy), budget=self.budget)

    def plan(self, space):
        """:class:`~pfmocap.sampling.Plan` of the chosen strategy on ``space`` (particles per
        layer and layers from the budget)."""
        return self.build_strategy().plan(space)
