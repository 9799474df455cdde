"""Presentation of results: terminal tables now, the design-review report later.

Reads results and computes nothing.
"""

from .files import write_atomically, write_json
from .text import analysis_table, solution_summary

__all__ = ["analysis_table", "solution_summary", "write_atomically", "write_json", "write_solution"]


def write_solution(solution, out_dir):
    """Write ``design.json`` of a solve into ``out_dir``, whole or not at all."""
    return write_atomically(out_dir, lambda tmp: write_json(tmp / "design.json", solution.to_json()))
