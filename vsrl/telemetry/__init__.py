"""Telemetry: episode history, summary metrics, figures and rerun recordings.

The only vsrl package that imports rerun. It receives plain numpy arrays and Python scalars and
imports no other vsrl package (nor mujoco, dm_control or torch).
"""

from .areas import PixelRect, normalize_areas
from .recorder import MODES, Recorder, RerunRecorder, make_recorder
from .summary import TABLE3_ITERATIONS, format_summary_table, summarize, to_jsonable, write_summary_json
from .trajectory import Trajectory, read_csv

# plots is not imported here: it pulls in matplotlib, which a run without figures does not need.

__all__ = [
    "MODES",
    "TABLE3_ITERATIONS",
    "PixelRect",
    "Recorder",
    "RerunRecorder",
    "Trajectory",
    "format_summary_table",
    "make_recorder",
    "normalize_areas",
    "read_csv",
    "summarize",
    "to_jsonable",
    "write_summary_json",
]
