"""tdeadrc: ADRC with time-delay estimation for time-delay nonlinear systems.

Reproduces and extends Nahri, Du, van Wyk & Nyasulu, "Time-Delay Estimation Improves Active
Disturbance Rejection Control for Time-Delay Nonlinear Systems", Machines 12(8):552, 2024.
"""

from .plants.lti import LTIPlant
from .scenario.config import ConfigError, Controller, Scenario
from .scenario.load import load_scenario, shipped_names
from .sim.batch import BatchResult, simulate_batch
from .sim.export_c import export_c
from .sim.timeresp import Result, simulate, simulate_all
from .studies.sweep import sweep
from .studies.tune import tune

__version__ = "0.1.0"

__all__ = ["ConfigError", "Controller", "LTIPlant", "Result", "Scenario", "load_scenario",
           "shipped_names", "simulate", "simulate_all", "__version__",
           "BatchResult", "simulate_batch", "sweep", "tune", "export_c"]
