"""What a dataset is made of: one frozen, JSON-serialisable configuration.

The configuration and the dataset seed fully determine every table: episode ``i`` is
drawn from ``numpy.random.SeedSequence(seed, spawn_key=(i,))`` (the ``i``-th child of
``SeedSequence(seed)``) and uses map ``maps[i % len(maps)]``, whatever process or
worker computes it and in whatever order.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from raytrack.errors import InputError
from raytrack.simulation.measurements import RadioConfig

TRAJECTORIES = ("mixed", "random-walk", "waypoints")
"""``random-walk``: a bounded random walk from a random start that never crosses a
wall; ``waypoints``: one of the map's named walks, from a random waypoint (loops), in a
random direction, at a random speed; ``mixed``: either, with equal probability (random
walks only on maps without named walks)."""

_LICENSE = re.compile(r"^[a-z0-9][a-z0-9.+-]*$")

WAYPOINT_BRAKING_M_S2 = 1.5
"""Deceleration of a waypoint walk at its corners and stops
(:func:`raytrack.simulation.trajectory.along_waypoints`)."""


@dataclass(frozen=True, slots=True)
class DatasetConfig:
    """Everything that decides a dataset's content.

    Parameters
    ----------
    maps : tuple of str
        Bundled map names or mesh paths; episode ``i`` uses ``maps[i % len(maps)]``.
    episodes : int
        Number of episodes (>= 1).
    seconds : float
        Duration of each episode.
    rate_hz : float
        Epochs per second.
    trajectory : {"mixed", "random-walk", "waypoints"}
        How the ground truth is drawn (:data:`TRAJECTORIES`).
    v_max_m_s : float
        Largest truth speed; waypoint walks draw their speed from
        ``[min_speed_m_s, v_max_m_s]``.
    a_max_m_s2 : float
        Largest acceleration of the random walk.
    min_speed_m_s : float
        Slowest waypoint walk.
    min_anchors : int or None
        None: every anchor of the map in every episode; else a random subset of at least
        this many anchors per episode.
    radio : RadioConfig
        Carrier (None: the map's), bandwidth, reflections traced, link budget, detector.
    with_cir : bool
        Also write the band-limited CIR of every link (the ``cir`` table).
    seed : int
        Dataset seed (>= 0).
    episodes_per_shard : int
        Most episodes in one file of a table (:mod:`raytrack.datasets.layout`): a 20 s
        office episode adds about 1 MB to a ``paths`` shard.
    license : str
        Licence of the data, as the dataset card's front matter names it (a Hugging Face
        licence identifier such as ``cc-by-4.0``, ``apache-2.0`` or ``other``).
    wall_model : {"auto", "thin", "solid"} or None
        How every map's bodies are read (``load_building(wall_model=)``); None: each map's
        sidecar.
    allow_outside : bool
        Open scenes: anchors and walks may leave the mesh's bounding box.
    """

    maps: tuple[str, ...]
    episodes: int
    seconds: float = 20.0
    rate_hz: float = 10.0
    trajectory: str = "mixed"
    v_max_m_s: float = 1.5
    a_max_m_s2: float = 2.0
    min_speed_m_s: float = 0.6
    min_anchors: int | None = None
    radio: RadioConfig = field(default_factory=RadioConfig)
    with_cir: bool = False
    seed: int = 0
    episodes_per_shard: int = 100
    license: str = "cc-by-4.0"
    wall_model: str | None = None
    allow_outside: bool = False

    def __post_init__(self) -> None:
        maps = (self.maps,) if isinstance(self.maps, str) else tuple(str(m) for m in self.maps)
        object.__setattr__(self, "maps", maps)
        if not maps:
            raise InputError("a dataset needs at least one map")
        if not _is_int(self.episodes) or self.episodes < 1:
            raise InputError(f"episodes must be an integer >= 1, got {self.episodes!r}")
        for name in ("seconds", "rate_hz", "v_max_m_s", "a_max_m_s2", "min_speed_m_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"{name} must be a finite number > 0, got {value!r}")
        if int(round(self.seconds * self.rate_hz)) < 2:
            raise InputError(f"seconds × rate_hz must give at least 2 epochs, got {self.seconds} s × {self.rate_hz} Hz")
        if self.trajectory not in TRAJECTORIES:
            raise InputError(f"trajectory must be one of {', '.join(TRAJECTORIES)}, got {self.trajectory!r}")
        if self.min_speed_m_s > self.v_max_m_s:
            raise InputError(f"min_speed_m_s ({self.min_speed_m_s}) exceeds v_max_m_s ({self.v_max_m_s})")
        if self.trajectory != "random-walk" and self.a_max_m_s2 < WAYPOINT_BRAKING_M_S2:
            raise InputError(f"a_max_m_s2 = {self.a_max_m_s2} is below the {WAYPOINT_BRAKING_M_S2} m/s² that waypoint "
                             "walks brake with; use trajectory 'random-walk' for gentler motion")
        if self.min_anchors is not None and (not _is_int(self.min_anchors) or self.min_anchors < 1):
            raise InputError(f"min_anchors must be an integer >= 1 or None, got {self.min_anchors!r}")
        if not _is_int(self.seed) or not 0 <= self.seed < 2**63:
            raise InputError(f"seed must be an integer in [0, 2^63), got {self.seed!r}")
        if not _is_int(self.episodes_per_shard) or self.episodes_per_shard < 1:
            raise InputError(f"episodes_per_shard must be an integer >= 1, got {self.episodes_per_shard!r}")
        if not (isinstance(self.license, str) and _LICENSE.match(self.license)):
            raise InputError(f"license must be a licence identifier such as 'cc-by-4.0' (lower case letters, digits, "
                             f"'.', '-', '+'), got {self.license!r}")
        if self.wall_model not in (None, "auto", "thin", "solid"):
            raise InputError(f"wall_model must be 'auto', 'thin', 'solid' or None, got {self.wall_model!r}")
        if not isinstance(self.allow_outside, bool):
            raise InputError(f"allow_outside must be True or False, got {self.allow_outside!r}")
        r = self.radio
        if not isinstance(r, RadioConfig):
            raise InputError(f"radio must be a RadioConfig, got {type(r).__name__}")
        if not _is_int(r.max_order) or not 0 <= r.max_order <= 6:
            raise InputError(f"max_order must be an integer in 0..6, got {r.max_order!r}")
        if not (math.isfinite(r.bandwidth_hz) and r.bandwidth_hz > 0):
            raise InputError(f"bandwidth_hz must be a finite number > 0, got {r.bandwidth_hz!r}")
        if r.frequency_hz is not None and not (math.isfinite(r.frequency_hz) and r.frequency_hz > 0):
            raise InputError(f"frequency_hz must be a finite number > 0, got {r.frequency_hz!r}")

    @property
    def num_epochs(self) -> int:
        return int(round(self.seconds * self.rate_hz))

    def map_of(self, episode: int) -> str:
        """The map of ``episode``."""
        return self.maps[episode % len(self.maps)]

    def seed_sequence(self, episode: int) -> np.random.SeedSequence:
        """The root of every random draw of ``episode`` (independent of who computes it)."""
        return np.random.SeedSequence(self.seed, spawn_key=(int(episode),))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["maps"] = list(self.maps)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> "DatasetConfig":
        """Inverse of :meth:`to_dict` (unknown keys are an error naming them)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"unknown dataset config key(s): {', '.join(unknown)}")
        d = dict(data)
        radio = d.pop("radio", {}) or {}
        radio_known = {f.name for f in fields(RadioConfig)}
        bad = sorted(set(radio) - radio_known)
        if bad:
            raise InputError(f"unknown radio config key(s): {', '.join(bad)}")
        return cls(radio=RadioConfig(**radio), **{**d, "maps": tuple(d.get("maps", ()))})


def _is_int(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)
