"""Presentation of results: terminal tables now, the design-review report later.

Reads results and computes nothing.
"""

from .text import analysis_table

__all__ = ["analysis_table"]
