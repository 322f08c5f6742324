"""The built-in drive simulator with fault injection (DESIGN.md section 10)."""

from .scenarios import SCENARIOS
from .simulator import SimConfig, output_paths, simulate

__all__ = ["SCENARIOS", "SimConfig", "output_paths", "simulate"]
