"""tdeadrc: ADRC with time-delay estimation for time-delay nonlinear systems.

Reproduces and extends Nahri, Du, van Wyk & Nyasulu, "Time-Delay Estimation Improves Active
Disturbance Rejection Control for Time-Delay Nonlinear Systems", Machines 12(8):552, 2024.
"""

from .config import ConfigError, Controller, Scenario
from .plant import LTIPlant
from .scenario import load_scenario, shipped_names
from .timeresp import Result, simulate, simulate_all
from .batch import BatchResult, simulate_batch
from .sweep import sweep
from .tune import tune

__version__ = "0.1.0"

__all__ = ["ConfigError", "Controller", "LTIPlant", "Result", "Scenario", "load_scenario",
           "shipped_names", "simulate", "simulate_all", "__version__",
           "BatchResult", "simulate_batch", "sweep", "tune"]
