"""The one error type of the optics core."""

from __future__ import annotations


class OpticsError(ValueError):
    """Input the optics core cannot work with; the message says why and what to change."""
