"""Exact image-source ray tracing: building + transmitter + receivers → paths.

``trace(building, tx_m, rx_m, max_order=2)`` is the one obvious call; ``Tracer`` keeps
the per-building and per-transmitter caches for repeated calls. ``Paths.interaction``
holds :class:`InteractionType` codes, the same as NVIDIA Sionna RT's (``REFLECTION`` and
``TRANSMISSION`` are raytrack's names for ``SPECULAR`` and ``REFRACTION``).
"""

from raytrack.tracing.paths import INTERACTION_NAMES, NONE, REFLECTION, TRANSMISSION, InteractionType, Paths
from raytrack.tracing.tracer import TraceConfig, Tracer, trace

__all__ = ["Paths", "TraceConfig", "Tracer", "trace", "InteractionType", "NONE", "REFLECTION", "TRANSMISSION",
           "INTERACTION_NAMES"]
