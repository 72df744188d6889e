"""Demonstrations from bags: joint states (through the arm kinematics) or task-space poses.

:mod:`.extract` holds the pipeline (:func:`extract_demonstrations`), :mod:`.report` what it
returns besides the demonstrations, :mod:`.figure` the report as text and as a figure; the steps
live in :mod:`.samples`, :mod:`.timebase`, :mod:`.filtering`, :mod:`.segments`, :mod:`.session`.

The names below are imported on first use (module ``__getattr__``, PEP 562), as in
:mod:`stable_ds_ros.learning`: importing a submodule (``demos.samples``) loads no other.
"""
from __future__ import annotations

from .. import lazy_exports

_HOME = {
    "DemoInfo": "report", "Drop": "report", "ExtractionReport": "report", "Trace": "report",
    "extract_demonstrations": "extract", "extract_demonstrations_with_report": "extract",
    "plot_segmentation": "figure", "report_lines": "figure",
}

__all__ = sorted(_HOME)


__getattr__, __dir__ = lazy_exports(__name__, _HOME, globals())
