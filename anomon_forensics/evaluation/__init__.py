"""``evaluate``: detection quality of the monitors and baselines against simulated truth."""

from .run import EvaluationSet, evaluate_drives
from .table import write_evaluation

__all__ = ["EvaluationSet", "evaluate_drives", "write_evaluation"]
