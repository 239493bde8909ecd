"""Run files: one YAML file that describes a run completely.

A run file names the method and gives every setting a run depends on; whatever it leaves out
takes its default (a method's parameters default to its packaged file). ``omnilab config show``
prints the effective configuration with every default filled in, and everything a run writes
(trial rows, tables, recordings) carries that configuration or its hash, so a result can be
rerun from what it wrote::

    method: spa                 # a name of omnilab.planning.methods.METHODS
    speed: 0.5                  # m/s: the ONE speed (the method's cruise speed and the limit)
    perception: exact           # exact: the simulator's ray cast; camera: render + vision
    layout: {seed: 7}           # or {seed: 7, file: my_layout.yaml} (the seed still seeds the noise)
    planner:                    # the method's parameters (only the fields that differ)
      idwa: {far_distance: 3.0}
    limits: {max_omega: 2.0, max_accel: 1.0, max_alpha: 4.0}   # the base: planner and simulator
    vision: {n_lines: 120, max_range: 4.0}   # also the exact sensor's lines and range
    calibration: my_cal.json    # what vision believes (a file or the mapping); null = the camera's own
    timing: {control_rate: 20.0, camera_fps: 15.0, latency: 0.0}
    trial: {time_limit: 60.0}
    noise: {range_noise: 0.0}

Overrides from the command line (``--set idwa.far_distance=3.0``) name a field by its dotted
path; a path that is not a top-level section is looked for in ``planner``, then in ``timing``,
``trial`` and ``noise`` (so ``--set idwa.near_distance=0.7`` and ``--set latency=0.1`` work).
Unknown keys, duplicate keys and values of the wrong type are refused with the file and the
field named.

**The effective configuration is the only configuration.** Whatever a setting implies for other
settings is expanded into those fields when the configuration is read (:func:`expand_presets`),
so ``omnilab config show``, recordings, tables and trial rows hold the values that ran and no
module changes a setting behind the file:

- ``planner`` left out (or partly given) is the method's packaged file;
- ``noise.camera_preset: realistic`` (camera mode) gives the vision fields of
  :func:`omnilab.sim.camera_presets.realistic_vision_fields`, its ``noise`` fields
  (image noise, blur, lighting), its true camera (``camera_calibration``) and what
  ``omnilab camera setup`` finds for it (``calibration``, with the self-mask);
- ``calibration: null`` is the camera's own (the true one; for the realistic preset, its setup
  result) and ``camera_calibration: null`` the preset's camera: both are written out in camera mode;
- a noiseless synthetic camera (camera mode, ``noise.image_noise`` 0) repeats its frame while the
  robot stands still, so ``vision.health.frozen_frames`` is 0 there.

**The rule: a field the configuration gives wins, whatever its value; a field it leaves out takes
what the preset implies.** ``--set vision.edge_level=0.5`` with the realistic preset gives 0.5,
and so does ``--set vision.edge_level=0`` give 0 (the preset's 0.4 only fills a field left out).
A configuration built in Python (``RunConfig(...)``, ``replace``) has no "left out": there a
field equal to its default counts as not given. A RunConfig remembers what was given
(:meth:`RunConfig.given_dict`), so ``cfg.updated(camera_preset="clean")`` expands again from it.
A written configuration (a recording's, a table's) gives every field: changing its preset changes
what the simulator renders, not the vision fields it recorded.

**Schema.** Every configuration omnilab writes carries ``schema:`` (:data:`SCHEMA`). A field
added later takes, for a configuration of an earlier schema that lacks it, the value that
reproduces the old runs (:data:`ADDED_FIELDS`); a renamed one moves (:data:`MOVED_FIELDS`). A run
file without ``schema:`` is read as written today (hand-written: today's defaults), except a
document omnilab wrote before schemas existed (a table's provenance file, a recording's
configuration: :func:`upgrade_config` with ``written=True``), which is schema 0.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Self

import yaml

from omnilab import __version__
from omnilab.camera.model import Calibration, load_calibration
from omnilab.params import (
    Params,
    ParamsError,
    check_nonnegative,
    check_positive,
    check_range,
    dump_text,
    load_mapping,
)
from omnilab.planning.base import VelocityLimits
from omnilab.planning.methods import RUN_FIELDS, build_planner, method, with_field
from omnilab.sim.camera_presets import (
    LEGACY_VISION_FIELDS,
    realistic_calibration,
    realistic_noise_fields,
    realistic_vision_calibration,
    realistic_vision_fields,
    setup_calibration,
)
from omnilab.sim.field import Layout, LayoutRules, generate_layout
from omnilab.vision.stage import VisionParams

PERCEPTIONS = ("exact", "camera")
SCHEMA = 1  # the schema of the configurations this omnilab writes (see ADDED_FIELDS)


@dataclass(frozen=True)
class LayoutSpec(Params):
    """Which obstacles: a generated layout (from the seed) or a layout file."""

    seed: int = 7  # seeds the layout, the simulator and the sensors
    file: str | None = None  # a layout file (Layout.save: YAML or JSON); the seed still seeds the noise
    rules: LayoutRules = field(default_factory=LayoutRules)  # how generated layouts are placed

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ParamsError(f"seed must be an integer >= 0, got {self.seed!r}")

    def build(self) -> Layout:
        """The layout: the file's (read as every file of a run: YAML or JSON, strict keys; a run
        file's relative path is relative to the run file), else generated from the seed."""
        if self.file is not None:
            try:
                return Layout.load(self.file)
            except ParamsError as exc:
                raise ParamsError(f"layout.file: {exc}") from None
        return generate_layout(self.seed, self.rules)


@dataclass(frozen=True)
class TimingParams(Params):
    """When frames are taken and commands computed (simulator and robot alike)."""

    control_rate: float = 20.0  # Hz, planner and command rate (the team: 10-50)
    camera_fps: float = 15.0  # Hz, frame (scan) rate of the camera or range sensor (team: 15)
    latency: float = 0.0  # s, from frame capture to the command computed from it

    def __post_init__(self) -> None:
        check_positive("control_rate", self.control_rate)
        check_positive("camera_fps", self.camera_fps)
        check_nonnegative("latency", self.latency)


@dataclass(frozen=True)
class TrialParams(Params):
    """How a simulator trial runs and ends."""

    time_limit: float = 60.0  # s, simulated time before the trial is called a timeout
    goal_tolerance: float = 0.15  # m, robot centre to destination for success
    stall_time: float = 15.0  # s, "stuck" when it moved less than stall_distance in this long; 0 = off
    stall_distance: float = 0.10  # m, net displacement over stall_time below which it is stuck
    physics_dt: float = 0.01  # s, the simulator's fixed step (0.001..0.02)
    localisation: Literal["true", "odometry"] = "true"  # where the robot believes it is
    destination: Literal["given", "goal_seen"] = "given"  # robot runs: the given point, or in front of the yellow goal as the camera sees it

    def __post_init__(self) -> None:
        check_positive("time_limit", self.time_limit)
        check_positive("goal_tolerance", self.goal_tolerance)
        check_nonnegative("stall_time", self.stall_time)
        check_nonnegative("stall_distance", self.stall_distance)
        check_range("physics_dt", self.physics_dt, 0.001, 0.02)
        if self.localisation not in ("true", "odometry"):
            raise ParamsError(f"localisation must be 'true' or 'odometry', got {self.localisation!r}")
        if self.destination not in ("given", "goal_seen"):
            raise ParamsError(f"destination must be 'given' or 'goal_seen', got {self.destination!r}")


@dataclass(frozen=True)
class NoiseParams(Params):
    """What degrades the simulated sensors (all seeded from the layout seed)."""

    range_noise: float = 0.0  # m, std of Gaussian range noise (exact mode)
    dropout: float = 0.0  # 1, probability that a scan line reports nothing (exact mode)
    image_noise: float = 0.0  # grey levels, std of pixel noise (camera mode)
    blur_sigma: float = 0.0  # px, Gaussian blur of the rendered image (camera mode)
    lighting: float = 0.0  # 1, relative amplitude of uneven lighting (camera mode)
    camera_preset: Literal["clean", "realistic"] = "clean"  # synthetic camera (omnilab.sim.camera_presets)
    odometry_count_noise: float = 0.0  # counts, std of encoder count noise per control period
    odometry_yaw_walk: float = 0.0  # rad/sqrt(s), IMU yaw random walk

    def __post_init__(self) -> None:
        for name in ("range_noise", "image_noise", "blur_sigma", "odometry_count_noise", "odometry_yaw_walk"):
            check_nonnegative(name, getattr(self, name))
        check_range("dropout", self.dropout, 0.0, 1.0)
        check_range("lighting", self.lighting, 0.0, 0.8)
        if self.camera_preset not in ("clean", "realistic"):
            raise ParamsError(f"camera_preset must be 'clean' or 'realistic', got {self.camera_preset!r}")


# Sections looked into, in this order, for a --set path that is not a top-level field.
SHORTHAND_SECTIONS = ("planner", "timing", "trial", "noise")


@dataclass(frozen=True)
class RunConfig(Params):
    """A run, completely: see the module docstring. ``planner`` None means the method's packaged
    parameters; every ``speed`` inside it and ``limits.max_speed`` follow ``speed``, and every
    ``latency`` inside it follows ``timing.latency``."""

    method: str = "spa"  # a name of omnilab.planning.methods.METHODS
    speed: float = 0.25  # m/s, the one speed: the method's cruise speed and the speed limit
    perception: Literal["exact", "camera"] = "exact"  # exact ray cast or camera + vision
    layout: LayoutSpec = field(default_factory=LayoutSpec)  # obstacles and the seed
    planner: Params | None = None  # the method's parameters; None = its packaged file
    limits: VelocityLimits = field(default_factory=VelocityLimits)  # the base (planner and simulator); max_speed follows speed
    vision: VisionParams = field(default_factory=VisionParams)  # also the exact sensor's lines/range
    calibration: Calibration | None = None  # what vision believes; None = the camera's own
    camera_calibration: Calibration | None = None  # the simulated camera's truth; None = packaged default
    timing: TimingParams = field(default_factory=TimingParams)  # frame and control rates, latency
    trial: TrialParams = field(default_factory=TrialParams)  # simulator: time limit, end rules, physics
    noise: NoiseParams = field(default_factory=NoiseParams)  # simulator: sensor degradations

    def __post_init__(self) -> None:
        m = method(self.method)
        check_positive("speed", self.speed)
        if self.perception not in PERCEPTIONS:
            raise ParamsError(f"perception must be one of {PERCEPTIONS}, got {self.perception!r}")
        planner = m.default_params() if self.planner is None else self.planner
        if not isinstance(planner, m.params_type):
            raise ParamsError(f"planner: method {self.method!r} needs {m.params_type.__name__}, "
                              f"got {type(planner).__name__}")
        for name, value in self._run_fields().items():
            planner = with_field(planner, name, value)
        object.__setattr__(self, "planner", planner)
        if self.limits.max_speed != self.speed:
            object.__setattr__(self, "limits", self.limits.replace(max_speed=self.speed))
        # built in Python, not read from data: a field equal to its default counts as not given
        given: dict[str, Any] = {"vision": _changed(self.vision.to_dict(), VisionParams().to_dict()),
                                 "noise": _changed(self.noise.to_dict(), NoiseParams().to_dict())}
        for key in ("calibration", "camera_calibration"):
            if getattr(self, key) is not None:
                given[key] = getattr(self, key).to_dict()
        if self.perception == "camera" and (self.calibration is None or self.camera_calibration is None):
            expanded, _ = expand_presets({"perception": "camera", **copy.deepcopy(given)})
            object.__setattr__(self, "vision", VisionParams.from_dict(
                _deep_merge(self.vision.to_dict(), expanded["vision"]), _prefix="vision."))
            object.__setattr__(self, "noise", NoiseParams.from_dict(
                _deep_merge(self.noise.to_dict(), expanded["noise"]), _prefix="noise."))
            for key in ("calibration", "camera_calibration"):
                object.__setattr__(self, key, Calibration.from_dict(expanded[key]))
        object.__setattr__(self, "_given", given)

    def _run_fields(self) -> dict[str, float]:
        """The values of :data:`~omnilab.planning.methods.RUN_FIELDS` this run gives its method."""
        return {"speed": self.speed, "latency": self.timing.latency}

    # -- derived -------------------------------------------------------------------------------

    @property
    def seed(self) -> int:
        return self.layout.seed

    def with_seed(self, seed: int) -> RunConfig:
        return self.replace(layout=self.layout.replace(seed=int(seed)))

    def updated(self, *pairs: tuple[str, Any], **fields: Any) -> RunConfig:
        """A copy with overrides as ``--set`` takes them: ``cfg.updated(time_limit=6.0)``,
        ``cfg.updated(("idwa.far_distance", 3.0))`` (paths resolved as in the module docstring)."""
        return RunConfig.from_dict(apply_sets(self.given_dict(), [*pairs, *fields.items()]))

    def was_given(self, key: str) -> bool:
        """Whether the expanded section or calibration ``key`` (``"calibration"``, ``"vision"``,
        ...) was given rather than filled by the expansion (:func:`expand_presets`)."""
        return key in self._given

    def given_dict(self) -> dict[str, Any]:
        """:meth:`to_dict` with only what was given of the fields the expansion fills
        (:func:`expand_presets`: ``vision``, ``noise``, the calibrations), from which
        :meth:`updated` expands again."""
        d = self.to_dict()
        for key in EXPANDED_SECTIONS:
            if key in self._given:
                d[key] = copy.deepcopy(self._given[key])
            else:
                d.pop(key, None)
        return d

    def replace(self, **changes: Any) -> Self:
        """A copy with ``changes`` (whole fields). A change of what the expansion depends on
        (perception, noise, vision, calibrations) expands again (sections given as objects: their
        fields equal to the defaults count as not given); other changes keep what was given."""
        if not changes.keys() & EXPANSION_INPUTS:
            new = super().replace(**changes)
            object.__setattr__(new, "_given", self._given)
            return new
        planner = changes.pop("planner", dataclasses.MISSING)
        d = self.given_dict()
        if planner is None:  # the method's packaged parameters
            d.pop("planner")
        for key, value in changes.items():
            if isinstance(value, Params) and key in ("vision", "noise"):
                value = _changed(value.to_dict(), type(value)().to_dict())
            elif isinstance(value, Params):
                value = value.to_dict()
            d[key] = value
        new = RunConfig.from_dict(d)
        if planner is not None and planner is not dataclasses.MISSING:
            given = new._given
            new = super(RunConfig, new).replace(planner=planner)
            object.__setattr__(new, "_given", given)
        return new

    def build_planner(self):
        """The method's planner with these parameters and limits."""
        return build_planner(self.method, self.planner, self.limits)

    def build_vision(self, camera_calibration: Calibration | None = None):
        """The vision stage, seeing through ``calibration`` (or the camera's own)."""
        from omnilab.vision.stage import Vision

        return Vision(self.calibration or camera_calibration or self.true_camera(), self.vision)

    def true_camera(self) -> Calibration:
        """The simulated camera's true calibration (in camera mode always written out: the
        preset's camera unless ``camera_calibration`` gives one)."""
        return self.camera_calibration or load_calibration()

    # -- files -----------------------------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, _prefix: str = "", base_dir: Path | None = None) -> Self:
        """A run from plain data (a parsed run file). ``planner`` is merged over the method's
        packaged parameters; calibrations may be file names (relative to ``base_dir``)."""
        if not isinstance(data, dict):
            raise ParamsError(f"run configuration: expected a mapping, got {type(data).__name__}")
        data = dict(data)
        if "schema" in data:
            data = upgrade_config(data, "configuration")
            data.pop("schema")
        name = data.get("method", "spa")
        if not isinstance(name, str):
            raise ParamsError(f"method must be a string, got {name!r}")
        m = method(name)
        speed = data.get("speed", 0.25)
        planner_data = data.pop("planner", None)
        data = resolve_paths(data, base_dir)
        for key in ("calibration", "camera_calibration"):
            if isinstance(data.get(key), str):
                data[key] = load_calibration(data[key]).to_dict()
        limits = data.get("limits")
        if isinstance(limits, dict) and "max_speed" in limits and limits["max_speed"] != speed:
            raise ParamsError(f"limits.max_speed ({limits['max_speed']}) differs from speed ({speed}): "
                              "the speed is set once, by the top-level `speed` (m/s)")
        given = {k: copy.deepcopy(data[k]) for k in EXPANDED_SECTIONS if data.get(k) is not None}
        data, _ = expand_presets(data)
        cfg = super().from_dict(data)
        if planner_data is not None:
            if not isinstance(planner_data, dict):
                raise ParamsError(f"planner must be a mapping, got {type(planner_data).__name__}")
            merged = _deep_merge(m.default_params().to_dict(), planner_data)
            planner = m.params_type.from_dict(merged, _prefix="planner.")
            own = {"speed": ("speed", "the speed is set once, by the top-level `speed` (m/s)"),
                   "latency": ("timing.latency", "the latency is set once, by `timing.latency` (s)")}
            for fname, value in _raw_run_fields(planner_data):
                expected = cfg._run_fields()[fname.rsplit(".", 1)[-1]]
                if value != expected:
                    where, why = own[fname.rsplit(".", 1)[-1]]
                    raise ParamsError(f"planner.{fname} ({value}) differs from {where} ({expected}): {why}")
            cfg = super(RunConfig, cfg).replace(planner=planner)
        object.__setattr__(cfg, "_given", given)
        return cfg

    def to_dict(self) -> dict[str, Any]:
        """Plain data of every field, without the copies of the run's speed and latency
        (``limits.max_speed`` and the planner's ``speed`` and ``latency`` fields follow ``speed``
        and ``timing.latency``, so they are not written twice)."""
        d = super().to_dict()
        d["limits"].pop("max_speed", None)
        d["planner"] = _without_run_fields(d["planner"])
        return {"schema": SCHEMA, **d}

    def dumps(self, suffix: str = ".yaml") -> str:
        return dump_text(self.to_dict(), suffix)


def resolve_paths(data: Mapping[str, Any], base_dir: Path | None) -> dict[str, Any]:
    """``data`` (a raw run mapping) with the files it names (``calibration``,
    ``camera_calibration``, ``layout.file``) made absolute: relative to ``base_dir`` (the folder of
    the file that names them) or, without one, to the working directory."""
    out = dict(data)
    base = Path.cwd() if base_dir is None else Path(base_dir)
    for key in ("calibration", "camera_calibration"):
        if isinstance(out.get(key), str):
            out[key] = str(base / Path(out[key]).expanduser())
    layout = out.get("layout")
    if isinstance(layout, Mapping) and isinstance(layout.get("file"), str):
        out["layout"] = {**layout, "file": str(base / Path(layout["file"]).expanduser())}
    return out


def _raw_run_fields(data: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted name, value) of every key of RUN_FIELDS in a raw nested mapping."""
    out: list[tuple[str, Any]] = []
    for k, v in data.items():
        if k in RUN_FIELDS:
            out.append((prefix + k, v))
        elif isinstance(v, Mapping):
            out.extend(_raw_run_fields(v, f"{prefix}{k}."))
    return out


def _without_run_fields(data: dict[str, Any]) -> dict[str, Any]:
    return {k: _without_run_fields(v) if isinstance(v, dict) else v for k, v in data.items()
            if k not in RUN_FIELDS}


def _deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


# -- the expansion ----------------------------------------------------------------------------------

EXPANDED_SECTIONS = ("vision", "noise", "calibration", "camera_calibration")  # what expand_presets fills
EXPANSION_INPUTS = frozenset({"perception", *EXPANDED_SECTIONS})  # what it depends on


def _changed(d: Mapping[str, Any], default: Mapping[str, Any]) -> dict[str, Any]:
    """The leaves of ``d`` that differ from ``default`` (nested mappings compared leaf by leaf)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping) and isinstance(default.get(k), Mapping):
            sub = _changed(v, default[k])
            if sub:
                out[k] = sub
        elif k not in default or v != default[k]:
            out[k] = v
    return out


def expand_presets(data: Mapping[str, Any]) -> tuple[dict[str, Any], frozenset[str]]:
    """``data`` (a raw run mapping, calibrations as mappings) with what its settings imply written
    into the fields it leaves out (the module docstring lists them), and the dotted paths filled.
    Only camera mode implies anything; a field ``data`` gives is never changed."""
    out = copy.deepcopy(dict(data))
    if out.get("perception", "exact") != "camera" or not isinstance(out.get("noise", {}), dict):
        return out, frozenset()
    filled: set[str] = set()

    def fill(path: str, value: Any) -> None:
        *parents, leaf = path.split(".")
        node = out
        for part in parents:
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            elif not isinstance(child, dict):
                return  # not a section: refused when the configuration is built
            else:
                child = node[part] = dict(child)
            node = child
        if leaf not in node:
            node[leaf] = value
            filled.add(path)

    name = (out.get("noise") or {}).get("camera_preset", NoiseParams().camera_preset)
    realistic = name == "realistic"
    if realistic:
        for k, v in realistic_vision_fields().items():
            fill(f"vision.{k}", v)
        for k, v in realistic_noise_fields().items():
            fill(f"noise.{k}", v)
    # null calibrations are references (the preset's camera, and that camera's own calibration)
    if out.get("camera_calibration") is None:
        out["camera_calibration"] = (realistic_calibration() if realistic else load_calibration()).to_dict()
        filled.add("camera_calibration")
    if out.get("calibration") is None:
        truth = Calibration.from_dict(out["camera_calibration"], _prefix="camera_calibration.")
        out["calibration"] = (setup_calibration(truth) if realistic else truth).to_dict()
        filled.add("calibration")
    if (out.get("noise") or {}).get("image_noise", NoiseParams().image_noise) == 0:
        # a noiseless synthetic camera repeats its frame while the robot stands still
        fill("vision.health.frozen_frames", 0)
    return out, frozenset(filled)


def config_hash(cfg: RunConfig | Mapping[str, Any]) -> str:
    """A short, stable hash of the effective configuration (12 hex digits of SHA-256)."""
    data = cfg.to_dict() if isinstance(cfg, RunConfig) else cfg
    data = {k: v for k, v in data.items() if k != "schema"}  # the values, not how they are written
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


PROVENANCE_KEYS = frozenset({"omnilab_version", "config_hash", "config_file", "config"})  # provenance()'s keys


def provenance(cfg: RunConfig, source: str | Path | None = None) -> dict[str, Any]:
    """What every output records beside its results: the configuration, its hash, the file it
    came from and the software version. :func:`load_run_config` reads such a document back as
    the run it describes."""
    return {"omnilab_version": __version__, "config_hash": config_hash(cfg),
            "config_file": None if source is None else str(source), "config": cfg.to_dict()}


def run_mapping(data: Mapping[str, Any]) -> tuple[dict[str, Any], str | None]:
    """A run file's mapping as it is, or, for a :func:`provenance` document (a table's
    ``<stem>_<perception>_config.yaml``), the configuration it holds; and the hash recorded
    with it (None for a plain run file)."""
    if isinstance(data.get("config"), Mapping) and "config_hash" in data and set(data) <= PROVENANCE_KEYS:
        return dict(data["config"]), str(data["config_hash"])
    return dict(data), None


# -- overrides -----------------------------------------------------------------------------------


def parse_set(text: str) -> tuple[str, list[Any]]:
    """``"idwa.near_distance=0.6,0.7"`` -> ("idwa.near_distance", [0.6, 0.7]); values are YAML
    scalars (numbers, true/false, null, strings)."""
    if "=" not in text:
        raise ParamsError(f"--set {text!r}: expected KEY=VALUE (for example idwa.far_distance=3.0)")
    key, _, value = text.partition("=")
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ParamsError(f"--set {text!r}: the key must be a dotted field path")
    values = []
    for item in value.split(","):
        try:
            values.append(yaml.safe_load(item.strip()) if item.strip() else "")
        except yaml.YAMLError as exc:
            raise ParamsError(f"--set {text!r}: cannot read value {item!r}: {exc}") from None
    return key, values


def resolve_key(key: str, method_name: str) -> list[str]:
    """The full dotted path of an override key (see the module docstring)."""
    parts = key.split(".")
    top = {f.name for f in dataclasses.fields(RunConfig)}
    if parts[0] in top:
        return parts
    sections = {"planner": method(method_name).params_type, "timing": TimingParams,
                "trial": TrialParams, "noise": NoiseParams}
    for section in SHORTHAND_SECTIONS:
        if parts[0] in {f.name for f in dataclasses.fields(sections[section])}:
            return [section, *parts]
    raise ParamsError(f"--set {key}: no such field (a top-level section, or a field of "
                      f"{', '.join(SHORTHAND_SECTIONS)}; `omnilab config show` lists them)")


def apply_sets(data: dict[str, Any], sets: Iterable[tuple[str, Any]]) -> dict[str, Any]:
    """``data`` (a raw run mapping) with each (key, value) override set at its resolved path."""
    out = copy.deepcopy(data)
    sets = list(sets)
    for key, value in sets:  # the method first: it decides where planner fields are
        if key == "method":
            out["method"] = value
    name = out.get("method", "spa")
    for key, value in sets:
        if key == "method":
            continue
        path = moved_key(resolve_key(key, name), f"--set {key}")
        node = out
        for part in path[:-1]:
            child = node.get(part)
            if child is None:
                child = {}
            elif not isinstance(child, dict):
                raise ParamsError(f"--set {key}: {part} is not a section")
            node[part] = child = dict(child)
            node = child
        node[path[-1]] = value
    return out


# Fields added to the run file after configurations were written without them: (dotted key, the
# SCHEMA it was added in, the value that reproduces the runs from before it existed). A written
# configuration of an earlier schema that lacks the key loads with that value (planner keys: where
# the method has the field). Adding a field: raise SCHEMA by one and add its row with the new number.
# A row names today's key: moves (MOVED_FIELDS) are applied first, so when a field moves, its row
# moves with it (tests/test_runfile.py checks the rows against the shipped sample's keys).
ADDED_FIELDS: tuple[tuple[str, int, Any], ...] = (
    # after the shipped sample recording (omnilab/data/recordings), before schemas (schema 0):
    ("planner.idwa.face_guard.time", 1, 0.0),  # the face guard off (spa.yaml has 0.1 since)
    ("planner.idwa.crossed.rule", 1, "middle"),  # crossed edges: the middle, as before the rule
    ("vision.bridge_px", 1, 0),  # no mount bridges
    ("vision.neighbour_lines", 1, 2),  # behind_mount "neighbours" came with it: unused before
    ("vision.neighbour_tolerance", 1, 0.1),  # likewise
    ("vision.blind_memory", 1, 0.0),  # no blind-zone memory
    ("vision.blind_memory_reach", 1, 1.0),  # unused without the memory
    ("vision.edge_level", 1, 0.0),  # no sub-pixel edges: the first obstacle pixel's entry
    ("vision.edge_window_px", 1, 3),  # unused without sub-pixel edges
    ("vision.fringe_check", 1, False),  # no mount-fringe check
    # after schema 1 was introduced, in the same round (so schema 1 still: no file carries them yet)
    ("vision.exposure_sectors", 1, 1),  # one sector: the levels of the whole frame
    ("vision.black_reference", 1, 25.0),  # used by the "levels" exposure only
    ("vision.black_percentile", 1, 10.0),  # likewise
    ("vision.boundary_max_width", 1, 0.0),  # any red run is the boundary, as before
    ("vision.obstacle_class", 1, "black"),  # the paper's black obstacles
    ("vision.ball_hue_lo", 1, 10.0),  # used by the "not_floor" class only
    ("vision.ball_hue_hi", 1, 45.0),  # likewise
    ("vision.ball_s_min", 1, 120),  # likewise
    ("vision.health.carry_verdict", 1, False),  # a tick re-planning on a frame did not carry its verdict
    ("trial.destination", 1, "given"),  # the destination was the given point
    ("planner.idwa.path_speed.rule", 1, "zones"),  # the ahead cone's slow zone, as before the free run
    ("planner.idwa.path_speed.margin", 1, 0.05),  # used by the "free_run" rule only
    ("planner.idwa.path_speed.stop_gap", 1, 0.1),  # likewise
    ("planner.idwa.path_speed.along", 1, "heading"),  # likewise
    ("planner.window_origin", 1, "measured"),  # SPA's velocity window around the measured velocity
)

# What omnilab before schema 1 applied at run time behind the file (omnilab.sim.trial): the
# realistic preset's vision fields replaced these only where they held the default, the others always.
_LEGACY_PRESET_IF_DEFAULT = frozenset({"blind_memory", "edge_level", "mask_margin_px", "red_hue_hi"})


def _field_exists(data: Mapping[str, Any], path: str) -> bool:
    """Whether ``path`` names a field of the run ``data`` describes (``planner``: of its method)."""
    import typing

    parts = path.split(".")
    tp: Any = RunConfig
    for i, part in enumerate(parts):
        if i == 1 and parts[0] == "planner":
            tp = method(data.get("method", "spa")).params_type
        if not (isinstance(tp, type) and dataclasses.is_dataclass(tp)):
            return False
        if part not in {f.name for f in dataclasses.fields(tp)}:
            return False
        tp = typing.get_type_hints(tp)[part]
        args = [a for a in typing.get_args(tp) if isinstance(a, type) and issubclass(a, Params)]
        if args:
            tp = args[0]
    return True


def _upgrade_legacy(data: dict[str, Any]) -> dict[str, Any]:
    """A schema-0 configuration with what omnilab applied behind it at run time written in."""
    if data.get("perception") != "camera":
        return data
    noise = dict(data.get("noise") or {})
    vision = copy.deepcopy(dict(data.get("vision") or {}))
    if noise.get("camera_preset") == "realistic":
        default = VisionParams().to_dict()
        for k, v in {**realistic_vision_fields(), **dict(LEGACY_VISION_FIELDS)}.items():
            if k not in _LEGACY_PRESET_IF_DEFAULT or vision.get(k, default[k]) == default[k]:
                vision[k] = v
        noise.update(realistic_noise_fields())  # the renderer ignored the noise fields
        cc = data.get("camera_calibration")
        base = Calibration.from_dict(cc) if isinstance(cc, dict) else None
        data["camera_calibration"] = realistic_calibration(base).to_dict()
        if data.get("calibration") is None:
            data["calibration"] = realistic_vision_calibration(base).to_dict()
    elif noise.get("image_noise", 0.0) == 0:
        health = dict(vision.get("health") or {})
        if health.get("frozen_frames", 5):
            health["frozen_frames"] = 0
        vision["health"] = health
    data["noise"], data["vision"] = noise, vision
    return data


def upgrade_config(data: Mapping[str, Any], where: str = "configuration", written: bool = False) -> dict[str, Any]:
    """``data`` (a raw run mapping) as a configuration of today's :data:`SCHEMA`: fields moved
    (:data:`MOVED_FIELDS`) and, for an earlier schema, the fields added since
    (:data:`ADDED_FIELDS`) and what omnilab then applied behind the file written in. Its schema is
    its ``schema:`` key; without one, 0 for a configuration omnilab wrote (``written``) and today's
    for a hand-written run file."""
    out = upgrade_fields(data, where)
    schema = out.pop("schema", 0 if written else SCHEMA)
    if isinstance(schema, bool) or not isinstance(schema, int) or schema < 0:
        raise ParamsError(f"{where}: schema must be an integer >= 0, got {schema!r}")
    if schema > SCHEMA:
        raise ParamsError(f"{where}: schema {schema} was written by a later omnilab (this one reads up to "
                          f"{SCHEMA}): update omnilab")
    for path, added_in, value in ADDED_FIELDS:
        if added_in <= schema or not _field_exists(out, path):
            continue
        *parents, leaf = path.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                break
        else:
            node.setdefault(leaf, copy.deepcopy(value))
    if schema == 0 and written:
        out = _upgrade_legacy(out)
    return {"schema": SCHEMA, **out}


# Fields an earlier omnilab wrote that this one keeps elsewhere (old key -> new key, or None when
# the setting is gone). A configuration that holds one, above all one read back from a recording
# or a table's config file (which cannot be edited), loads with the value moved and a warning
# that names both keys; a key unknown here is still refused.
MOVED_FIELDS: tuple[tuple[str, str | None], ...] = (
    ("vision.max_black_fraction", "vision.health.max_dark_fraction"),  # frame health replaced it
    # The IDWA's own additions became stages with their own parameter sets (planning/idwa/stages.py);
    # its compiled twin is gone (one compiled form runs).
    ("planner.idwa.speed_rule", "planner.idwa.braking.rule"),
    ("planner.idwa.latency", "planner.idwa.braking.latency"),
    ("planner.idwa.brake_fraction", "planner.idwa.braking.brake_fraction"),
    ("planner.idwa.turn_time", "planner.idwa.speed_drops.turn_time"),
    ("planner.idwa.goal_slowdown", "planner.idwa.speed_drops.goal_slowdown"),
    ("planner.idwa.widen_after", "planner.idwa.widening.widen_after"),
    ("planner.idwa.narrow_after", "planner.idwa.widening.narrow_after"),
    ("planner.idwa.face_guard_time", "planner.idwa.face_guard.time"),
    ("planner.idwa.crossed_rule", "planner.idwa.crossed.rule"),
    ("planner.idwa.align_gain", "planner.idwa.alignment.gain"),
    ("planner.idwa.backend", None),
)


def moved_key(path: list[str], where: str) -> list[str]:
    """``path`` of a field, or its new path when it moved (:data:`MOVED_FIELDS`, with a warning, as a
    file's old key moves); refused when the field is no longer a setting."""
    for old, new in MOVED_FIELDS:
        if ".".join(path) == old:
            if new is None:
                raise ParamsError(f"{where}: {old} is no longer a setting")
            warnings.warn(f"{where}: {old} is now {new}", stacklevel=4)
            return new.split(".")
    return path


def upgrade_fields(data: Mapping[str, Any], where: str = "configuration") -> dict[str, Any]:
    """``data`` (a raw run mapping) with every field of :data:`MOVED_FIELDS` moved to its new key
    (a warning per field); refused when both the old and the new key are given."""
    out = copy.deepcopy(dict(data))
    for old, new in MOVED_FIELDS:
        *parents, leaf = old.split(".")
        node = out
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict) or leaf not in node:
            continue
        value = node.pop(leaf)
        if new is None:
            warnings.warn(f"{where}: {old} is no longer a setting; its value {value!r} is ignored",
                          stacklevel=3)
            continue
        *new_parents, new_leaf = new.split(".")
        target = out
        for part in new_parents:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise ParamsError(f"{where}: {part} is not a section (moving {old} to {new})")
        if new_leaf in target:
            raise ParamsError(f"{where}: both {old} (an earlier name) and {new} are given: keep {new}")
        target[new_leaf] = value
        warnings.warn(f"{where}: {old} is now {new} (value {value!r} moved)", stacklevel=3)
    return out


def load_run_config(path: str | Path | None = None, sets: Iterable[str | tuple[str, Any]] = (),
                    base: Mapping[str, Any] | None = None) -> RunConfig:
    """The run of file ``path`` (None: all defaults) with ``sets`` applied (``"k=v"`` strings or
    (key, value) pairs; a string with commas is a list, refused here: sweeps take lists)."""
    data: dict[str, Any] = upgrade_config(base or {})
    base_dir = recorded_hash = None
    if path is not None:
        path = Path(path)
        loaded, recorded_hash = run_mapping(load_mapping(path))
        loaded = resolve_paths(upgrade_config(loaded, str(path), written=recorded_hash is not None), path.parent)
        data = _deep_merge(data, loaded)
    pairs: list[tuple[str, Any]] = []
    for s in sets:
        if isinstance(s, str):
            key, values = parse_set(s)
            if len(values) != 1:
                raise ParamsError(f"--set {s}: one value expected here (lists are for `omnilab sweep`)")
            pairs.append((key, values[0]))
        else:
            pairs.append((s[0], s[1]))
    data = apply_sets(data, pairs)
    base_layout = (base or {}).get("layout")
    try:
        cfg = RunConfig.from_dict(data, base_dir=base_dir)
        if cfg.layout.file is not None and cfg.layout.file != (base_layout or {}).get("file"):
            cfg.layout.build()  # a layout file this run names: refused now, not at every trial
    except ParamsError as exc:
        if path is not None and str(path) not in str(exc):
            raise ParamsError(f"{path}: {exc}") from None
        raise
    if recorded_hash is not None and not pairs and base is None and (h := config_hash(cfg)) != recorded_hash:
        warnings.warn(f"{path}: the configuration hashes to {h}, not to the recorded config_hash "
                      f"{recorded_hash} (edited by hand, or written by another omnilab version)", stacklevel=2)
    return cfg


def grid(sets: Iterable[str]) -> list[tuple[str, list[tuple[str, Any]]]]:
    """The points of a sweep: every combination of the listed values, as (label, overrides)."""
    axes = [parse_set(s) for s in sets]
    points: list[tuple[str, list[tuple[str, Any]]]] = [("", [])]
    for key, values in axes:
        points = [(f"{label},{key}={v}".lstrip(","), [*pairs, (key, v)])
                  for label, pairs in points for v in values]
    return points

