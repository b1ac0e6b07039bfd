"""tdeadrc: ADRC with time-delay estimation for time-delay nonlinear systems.

Reproduces and extends Nahri, Du, van Wyk & Nyasulu, "Time-Delay Estimation Improves Active
Disturbance Rejection Control for Time-Delay Nonlinear Systems", Machines 12(8):552, 2024.

The public API is imported on first use (``tdeadrc.simulate`` loads the simulator when it is
first touched), so ``import tdeadrc`` and ``tdeadrc --help`` stay fast.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: public name -> module that defines it
_API = {
    "ConfigError": "tdeadrc.scenario.config",
    "InputError": "tdeadrc.errors",
    "Controller": "tdeadrc.scenario.config",
    "Scenario": "tdeadrc.scenario.config",
    "LTIPlant": "tdeadrc.plants.lti",
    "NonlinearPlant": "tdeadrc.plants.nonlinear",
    "simulate_open_loop": "tdeadrc.plants.nonlinear",
    "load_scenario": "tdeadrc.scenario.load",
    "shipped_names": "tdeadrc.scenario.load",
    "Result": "tdeadrc.sim.timeresp",
    "simulate": "tdeadrc.sim.timeresp",
    "simulate_all": "tdeadrc.sim.timeresp",
    "BatchResult": "tdeadrc.sim.batch",
    "simulate_batch": "tdeadrc.sim.batch",
    "RealTimeController": "tdeadrc.deploy.realtime",
    "realtime": "tdeadrc.deploy.realtime",
    "export_c": "tdeadrc.deploy.export_c",
    "sweep": "tdeadrc.studies.sweep",
    "tune": "tdeadrc.studies.tune",
}
#: public submodules reachable as attributes
_MODULES = {"export": "tdeadrc.export"}

__all__ = sorted(_API) + sorted(_MODULES) + ["__version__"]


def __getattr__(name: str) -> Any:
    if name in _API:
        value = getattr(importlib.import_module(_API[name]), name)
    elif name in _MODULES:
        value = importlib.import_module(_MODULES[name])
    else:
        raise AttributeError(f"module 'tdeadrc' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # for type checkers and IDEs; at run time the names load lazily
    from .errors import InputError
    from .plants.lti import LTIPlant
    from .plants.nonlinear import NonlinearPlant, simulate_open_loop
    from .scenario.config import ConfigError, Controller, Scenario
    from .scenario.load import load_scenario, shipped_names
    from . import export
    from .sim.batch import BatchResult, simulate_batch
    from .deploy.export_c import export_c
    from .deploy.realtime import RealTimeController, realtime
    from .sim.timeresp import Result, simulate, simulate_all
    from .studies.sweep import sweep
    from .studies.tune import tune
