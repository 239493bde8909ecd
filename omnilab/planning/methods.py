"""The four methods of the paper's Table 2, selectable by name, with parameters from data/.

========== ============================================================ ========================
name       method                                                       parameters
========== ============================================================ ========================
``spa``    the paper's SPA: IDWA, then the APF protection (Eqs. 6-8)     data/methods/spa.yaml
``dwa_apf`` the original DWA (Fox 1997) with the same APF protection     data/methods/dwa_apf.yaml
``apf``    the APF only (Khatib; Eqs. 5.1-5.3)                          data/methods/apf.yaml
``dwa``    the DWA only                                                 data/methods/dwa.yaml
========== ============================================================ ========================

Each file is a mapping of sections (``idwa``, ``dwa``, ``apf``) loaded into the frozen
dataclasses below; an unknown or missing field is refused with a message naming it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from omnilab.params import Params, ParamsError
from omnilab.planning.apf import APF, APFParams
from omnilab.planning.base import Planner, VelocityLimits
from omnilab.planning.dwa import DWA, DWAParams
from omnilab.planning.spa import SPA, Protected, SPAParams

METHOD_NAMES = ("spa", "dwa_apf", "apf", "dwa")
METHODS_DIR = Path(__file__).resolve().parent.parent.parent / "data" / "methods"


@dataclass(frozen=True)
class DWAAPFParams(Params):
    """The original DWA and the APF protection on its output (data/methods/dwa_apf.yaml)."""

    dwa: DWAParams = field(default_factory=DWAParams)  # the classic DWA (Fox 1997)
    apf: APFParams = field(default_factory=APFParams)  # the protection (Eqs. 6-8), as SPA's
    accel_window: bool = True  # keep the protected command within max_accel * dt of the velocity


@dataclass(frozen=True)
class APFOnlyParams(Params):
    """The APF only (data/methods/apf.yaml)."""

    apf: APFParams = field(default_factory=APFParams)  # Khatib's field, Eqs. 5.1-5.3


@dataclass(frozen=True)
class DWAOnlyParams(Params):
    """The DWA only (data/methods/dwa.yaml)."""

    dwa: DWAParams = field(default_factory=DWAParams)  # the classic DWA (Fox 1997)


def params_class(name: str) -> type[Params]:
    """The parameter dataclass of method ``name``."""
    classes = {"spa": SPAParams, "dwa_apf": DWAAPFParams, "apf": APFOnlyParams, "dwa": DWAOnlyParams}
    if name not in classes:
        raise ValueError(f"unknown method {name!r}: choose one of {', '.join(METHOD_NAMES)}")
    return classes[name]


def default_params_path(name: str) -> Path:
    """data/methods/<name>.yaml."""
    params_class(name)
    return METHODS_DIR / f"{name}.yaml"


def load_method_params(name: str, params_path: str | Path | None = None) -> Params:
    """The parameters of method ``name`` from ``params_path`` (default data/methods/<name>.yaml)."""
    cls = params_class(name)
    path = Path(params_path) if params_path is not None else default_params_path(name)
    try:
        return cls.load(path)
    except ParamsError as exc:
        msg = str(exc)
        raise ParamsError(msg if str(path) in msg else f"{path}: {msg}") from None


def build_planner(name: str, params: Params, limits: VelocityLimits | None = None) -> Planner:
    """The planner of method ``name`` from already loaded ``params`` (see :func:`params_class`)."""
    cls = params_class(name)
    if not isinstance(params, cls):
        raise TypeError(f"method {name!r} needs {cls.__name__}, got {type(params).__name__}")
    limits = limits or VelocityLimits()
    if isinstance(params, SPAParams):
        return SPA(params, limits)
    if isinstance(params, DWAAPFParams):
        return Protected(DWA(params.dwa, limits, name="dwa"), params.apf, limits, name="dwa_apf",
                         accel_window=params.accel_window)
    if isinstance(params, APFOnlyParams):
        return APF(params.apf, limits, name="apf")
    assert isinstance(params, DWAOnlyParams)
    return DWA(params.dwa, limits, name="dwa")


def make_planner(name: str, params_path: str | Path | None = None,
                 limits: VelocityLimits | None = None) -> Planner:
    """A planner for one of :data:`METHOD_NAMES` with its parameters from ``params_path``
    (default data/methods/<name>.yaml) and ``limits`` (default :class:`VelocityLimits`)."""
    return build_planner(name, load_method_params(name, params_path), limits)
