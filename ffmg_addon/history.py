"""A foil's per-iteration records, stitched across runs: a run continued by Step Foil appends to
what the stored run recorded, and a field an older version did not record reads as NaN.

Plain numpy; the Blender layer stores the results on the foil object.
"""

from __future__ import annotations

import numpy as np


def stitch_history(stats, fields, old=None, first: int = 0) -> dict:
    """{field: values of iterations 0..K} from this run's per-iteration ``stats`` (dicts), after
    the ``first + 1`` values ``old`` holds (None for a new run)."""
    new = {name: np.array([s.get(name, np.nan) for s in stats], dtype=np.float64) for name in fields}
    if old is None:
        return new
    missing = np.full(first + 1, np.nan)
    return {k: np.concatenate([np.asarray(old.get(k, missing), dtype=np.float64), new[k]]) for k in fields}


def stitch_tests(rows, fields, old) -> dict:
    """The test-point records in long form (``iteration``, ``vertex`` and per field rows × 3),
    ``old``'s followed by this run's ``rows`` of (iteration, vertex indices, stats); a field
    missing from a row's stats reads as zeros."""
    parts = {k: [np.asarray(old[k]).reshape(-1, 3) if k in fields else np.asarray(old[k])] for k in old}
    for k, verts, stats in rows:
        parts["iteration"].append(np.full(len(verts), k))
        parts["vertex"].append(verts)
        for name in fields:
            parts[name].append(np.asarray(stats.get(f"test_{name}", np.zeros((len(verts), 3)))).reshape(-1, 3))
    return {k: np.concatenate(v) for k, v in parts.items()}
