"""Accuracy of tracked joints against ground truth (HumanEva error)."""

from pfmocap.evaluate.humaneva import (
                                       LOST_MM,
                                       EvalError,
                                       EvalResult,
                                       evaluate_files,
                                       format_table,
                                       humaneva_error,
                                       resolve_joints_path,
)

__all__ = ["LOST_MM", "EvalError", "EvalResult", "evaluate_files", "format_table", "humaneva_error",
           "resolve_joints_path"]
