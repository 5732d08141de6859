"""IMFO Workbench: speed-adaptive learning from demonstration for the Kinova JACO."""

from imfo_runtime.precision import enable_float64

__version__ = "0.1.0"

__all__ = ["__version__", "enable_float64"]
