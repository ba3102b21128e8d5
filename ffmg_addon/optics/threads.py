"""Run a few numpy-heavy jobs at once on this machine's cores.

numpy releases the GIL inside its loops, so plain threads run array work in parallel. The
first job runs on the caller's thread, each other job on a helper thread of its own; an
exception in a helper is re-raised in the caller's thread once every job has finished.
"""

from __future__ import annotations

import os
import threading


def two_cores() -> bool:
    return (os.cpu_count() or 1) >= 2


def on_threads(jobs, parallel: bool = True, name: str = "ffmg-optics") -> list:
    """[job() for job in jobs], the others beside the first on helper threads if ``parallel``
    and there are two cores."""
    if not parallel or len(jobs) < 2 or not two_cores():
        return [job() for job in jobs]
    out, errors = [None] * len(jobs), []

    def run(k):
        try:
            out[k] = jobs[k]()
        except BaseException as exc:  # re-raised in the caller's thread
            errors.append(exc)

    helpers = [threading.Thread(target=run, args=(k,), name=name) for k in range(1, len(jobs))]
    for h in helpers:
        h.start()
    try:
        out[0] = jobs[0]()
    finally:
        for h in helpers:
            h.join()
    if errors:
        raise errors[0]
    return out
