"""The method registry: every planner a run can name, with its parameters, label and colour.

========== ============================================================ ==========================
name       method                                                       default parameters
========== ============================================================ ==========================
``spa``    the paper's SPA: IDWA, then the APF protection (Eqs. 6-8)     omnilab/data/methods/spa.yaml
``dwa_apf`` the original DWA (Fox 1997) with the same APF protection     .../dwa_apf.yaml
``apf``    the APF only (Khatib; Eqs. 5.1-5.3)                          .../apf.yaml
``dwa``    the DWA only                                                 .../dwa.yaml
``straight`` a baseline, not the paper's: straight at the goal, blind   (no parameters)
========== ============================================================ ==========================

Each parameter file is a mapping of sections (``idwa``, ``dwa``, ``apf``) loaded into the
method's frozen dataclass; an unknown or missing field is refused with a message naming it.
The command line, the tables, the figures and the notebooks all read names, labels and colours
from :data:`METHODS`, nowhere else.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omnilab.params import Params, ParamsError
from omnilab.planning.apf import APF, APFParams
from omnilab.planning.base import Planner, VelocityLimits
from omnilab.planning.baselines import GoStraight, StraightParams
from omnilab.planning.dwa import DWA, DWAParams
from omnilab.planning.spa import SPA, Protected, SPAParams


@dataclass(frozen=True)
class DWAAPFParams(Params):
    """The original DWA and the APF protection on its output (methods/dwa_apf.yaml)."""

    dwa: DWAParams = field(default_factory=DWAParams)  # the classic DWA (Fox 1997)
    apf: APFParams = field(default_factory=APFParams)  # the protection (Eqs. 6-8), as SPA's
    accel_window: bool = True  # keep the protected command within max_accel * dt of the velocity


@dataclass(frozen=True)
class APFOnlyParams(Params):
    """The APF only (methods/apf.yaml)."""

    apf: APFParams = field(default_factory=APFParams)  # Khatib's field, Eqs. 5.1-5.3


@dataclass(frozen=True)
class DWAOnlyParams(Params):
    """The DWA only (methods/dwa.yaml)."""

    dwa: DWAParams = field(default_factory=DWAParams)  # the classic DWA (Fox 1997)


def _spa(p: SPAParams, limits: VelocityLimits) -> Planner:
    return SPA(p, limits)


def _dwa_apf(p: DWAAPFParams, limits: VelocityLimits) -> Planner:
    return Protected(DWA(p.dwa, limits, name="dwa"), p.apf, limits, name="dwa_apf", accel_window=p.accel_window)


def _apf(p: APFOnlyParams, limits: VelocityLimits) -> Planner:
    return APF(p.apf, limits, name="apf")


def _dwa(p: DWAOnlyParams, limits: VelocityLimits) -> Planner:
    return DWA(p.dwa, limits, name="dwa")


def _straight(p: StraightParams, limits: VelocityLimits) -> Planner:
    return GoStraight(p, limits)


@dataclass(frozen=True)
class Method:
    """One entry of the registry."""

    name: str  # what runs, files and the command line call it
    label: str  # what tables and figures print
    colour: tuple[int, int, int]  # RGB in figures and recordings
    params_type: type[Params]  # its parameter dataclass
    build: Callable[[Any, VelocityLimits], Planner]  # (params, limits) -> planner
    paper: bool = True  # one of the paper's Table 2 methods
    description: str = ""

    def default_params(self) -> Params:
        """Its packaged parameter file (``omnilab/data/methods/<name>.yaml``), or the dataclass
        defaults for a method that has none."""
        if not self.paper:
            return self.params_type()
        from omnilab import data

        path = data.path("methods", f"{self.name}.yaml")
        return _packaged_params(self.params_type, str(path), os.stat(path).st_mtime_ns)


METHODS: tuple[Method, ...] = (
    Method("spa", "SPA", (230, 60, 40), SPAParams, _spa,
           description="the paper's SPA: improved DWA (two windows, free areas), then the APF protection"),
    Method("dwa_apf", "DWA+APF", (40, 120, 230), DWAAPFParams, _dwa_apf,
           description="the original DWA (Fox 1997) with the same APF protection"),
    Method("apf", "APF", (240, 170, 20), APFOnlyParams, _apf, description="the APF only (Khatib)"),
    Method("dwa", "DWA", (150, 60, 200), DWAOnlyParams, _dwa, description="the DWA only (Fox 1997)"),
    Method("straight", "straight", (255, 140, 0), StraightParams, _straight, paper=False,
           description="a baseline: straight at the goal at full speed, seeing nothing"),
)
METHOD_NAMES = tuple(m.name for m in METHODS)  # every method a run can name
PAPER_METHODS = tuple(m.name for m in METHODS if m.paper)  # Table 2's four, in the paper's order


def method(name: str) -> Method:
    """The registry entry of ``name``; an unknown name is refused with the choices."""
    for m in METHODS:
        if m.name == name:
            return m
    raise ParamsError(f"unknown method {name!r}: choose one of {', '.join(METHOD_NAMES)}")


def params_class(name: str) -> type[Params]:
    """The parameter dataclass of method ``name``."""
    return method(name).params_type


@functools.lru_cache(maxsize=32)
def _packaged_params(cls: type[Params], path: str, mtime_ns: int) -> Params:
    """A packaged parameter file, parsed once for each time it was written (``mtime_ns``, so an
    edited file is read again): every run that names a method without its parameters (each
    trial of a table) gets the same frozen object instead of parsing the YAML again (~5 ms)."""
    return load_params_file(cls, path)


def load_params_file(cls: type[Params], path: str | Path) -> Params:
    """Parameters of type ``cls`` from a file; errors name the file."""
    try:
        return cls.load(path)
    except ParamsError as exc:
        msg = str(exc)
        raise ParamsError(msg if str(path) in msg else f"{path}: {msg}") from None


def load_method_params(name: str, params_path: str | Path | None = None) -> Params:
    """The parameters of method ``name`` from ``params_path`` (default: its packaged file)."""
    m = method(name)
    return m.default_params() if params_path is None else load_params_file(m.params_type, params_path)


RUN_FIELDS = ("speed", "latency")  # a method's fields that a run sets once, for all its parts


def with_field(p: Params, name: str, value: float) -> Params:
    """``p`` with every float field called ``name``, in nested parameter sets too, set to
    ``value``: how a run's one speed (m/s) and one latency (s) reach every part of a method."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(p):
        current = getattr(p, f.name)
        if f.name == name and isinstance(current, float):
            changes[f.name] = float(value)
        elif isinstance(current, Params):
            changes[f.name] = with_field(current, name, value)
    return p.replace(**changes) if changes else p


def with_speed(p: Params, speed: float) -> Params:
    """``p`` with every field named ``speed`` (m/s, a method's cruise speed) set to ``speed``."""
    return with_field(p, "speed", speed)


def build_planner(name: str, params: Params, limits: VelocityLimits | None = None) -> Planner:
    """The planner of method ``name`` from already loaded ``params`` (see :func:`params_class`)."""
    m = method(name)
    if not isinstance(params, m.params_type):
        raise TypeError(f"method {name!r} needs {m.params_type.__name__}, got {type(params).__name__}")
    return m.build(params, limits or VelocityLimits())


def make_planner(name: str, params_path: str | Path | None = None,
                 limits: VelocityLimits | None = None) -> Planner:
    """A planner for one of :data:`METHOD_NAMES` with its parameters from ``params_path``
    (default: its packaged file) and ``limits`` (default :class:`VelocityLimits`)."""
    return build_planner(name, load_method_params(name, params_path), limits)
