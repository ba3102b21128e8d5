"""``ffmg.export_diagnostics``: the foil's per-iteration history and test-point forces as CSV.

Two files: ``<name>.csv`` with one row per iteration (frame, volume, area, mean
nearest-neighbour distance, max displacement, fixed vertices, pressure ramp, Δt, ω_max), and
``<name>_forces.csv`` with one row per iteration and test vertex (pressure, elastic and total
force and the displacement, per component). Test vertices are picked with the ``test_vertices``
option of run_foil / step_foil, or by selecting foil vertices before step_foil.
"""

from __future__ import annotations

import csv
import os

import bpy
import numpy as np
from bpy.props import StringProperty
from bpy_extras.io_utils import ExportHelper

from .store import HISTORY_FIELDS, TEST_FIELDS, FoilRecord


def forces_path(filepath: str) -> str:
    stem, ext = os.path.splitext(filepath)
    return f"{stem}_forces{ext or '.csv'}"


def write_csv(record: FoilRecord, filepath: str) -> tuple[str, str]:
    hist = record.history
    k = len(next(iter(hist.values()))) if hist else 0
    with open(filepath, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["iteration", "frame", *HISTORY_FIELDS])
        for i in range(k):
            out.writerow(
                [i, record.frame_start + i, *(repr(float(hist[n][i])) if n in hist else "nan" for n in HISTORY_FIELDS)]
            )
    path2 = forces_path(filepath)
    tests = record.tests
    with open(path2, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["iteration", "frame", "vertex", *(f"{name}_{axis}" for name in TEST_FIELDS for axis in "xyz")])
        values = np.concatenate([np.asarray(tests[n]).reshape(-1, 3) for n in TEST_FIELDS], axis=1)
        for it, v, row in zip(tests["iteration"], tests["vertex"], values, strict=True):
            out.writerow([int(it), record.frame_start + int(it), int(v), *(repr(float(x)) for x in row)])
    return filepath, path2


class FFMG_OT_export_diagnostics(bpy.types.Operator, ExportHelper):
    """Write the active foil's per-iteration history and test-point forces (pressure, elastic, total) as CSV"""

    bl_idname = "ffmg.export_diagnostics"
    bl_label = "Export Diagnostics"
    bl_options = {"REGISTER"}

    filename_ext = ".csv"
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"})

    def execute(self, context):
        record = FoilRecord.load(context.active_object)
        if record is None:
            self.report({"ERROR"}, "The active object is not a foil made by FFMG: run the foil first")
            return {"CANCELLED"}
        path = bpy.path.abspath(self.filepath)
        if not path or os.path.isdir(path):
            self.report({"ERROR"}, "Give a file path for the CSV")
            return {"CANCELLED"}
        try:
            a, b = write_csv(record, path)
        except OSError as err:
            self.report({"ERROR"}, f"Cannot write {path}: {err}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Wrote {a} and {b}")
        return {"FINISHED"}


_classes = (FFMG_OT_export_diagnostics,)
register, unregister = bpy.utils.register_classes_factory(_classes)
