"""Where a dataset's rows live: train/validation/test splits and shards of many episodes.

Layout of a dataset folder ``DIR`` (schema versions 3 and 4)::

    DIR/TABLE/SPLIT-KKKKK-of-NNNNN.parquet   shard K of the N of one split, one per table
    DIR/dataset.json                          manifest (raytrack.datasets.manifest)
    DIR/README.md                             dataset card, with Hugging Face YAML front matter
    DIR/.parts/episode-NNNNN/TABLE.parquet    episodes computed but not yet in a shard
    DIR/.tmp/                                 work in progress (absent after a finished run)

The split of an episode depends only on its number and the number of episodes: the
first ``N - 2 (N // 10)`` episodes are ``train``, the next ``N // 10`` ``validation``,
the last ``N // 10`` ``test`` (a dataset of fewer than 10 episodes is all ``train``).
Episodes cycle through the maps, so every split of at least ``len(maps)`` episodes holds
every map. A split of ``n`` episodes is cut into ``ceil(n / episodes_per_shard)``
shards of consecutive episodes, as even as possible (the first ``n mod shards`` one
episode longer), and **row group k of a shard holds its k-th episode**, in every table:
a reader can fetch one episode without scanning a shard.

Schema versions 1 and 2 wrote one file per table and episode,
``DIR/TABLE/episode-NNNNN.parquet``; :func:`legacy_episode_files` finds them.
"""

from __future__ import annotations

import bisect
import re
from dataclasses import dataclass
from pathlib import Path

SPLITS = ("train", "validation", "test")
"""Split names, in episode order (the names Hugging Face ``datasets`` gives them)."""

HELD_OUT_DIVISOR = 10
"""Validation and test each hold ``episodes // HELD_OUT_DIVISOR`` episodes."""

SHARD_NAME = re.compile(r"^(train|validation|test)-(\d{5})-of-(\d{5})\.parquet$")
LEGACY_NAME = re.compile(r"^episode-(\d+)\.parquet$")


@dataclass(frozen=True, slots=True)
class Shard:
    """Consecutive episodes of one split, stored as one file per table.

    Attributes
    ----------
    split : str
        One of :data:`SPLITS`.
    index, count : int
        This shard's place among the ``count`` shards of its split.
    first : int
        Its first episode.
    num_episodes : int
        Episodes (= row groups of each of its files).
    """

    split: str
    index: int
    count: int
    first: int
    num_episodes: int

    def __post_init__(self) -> None:
        if self.split not in SPLITS or not 0 <= self.index < self.count or self.num_episodes < 1 or self.first < 0:
            raise ValueError(f"not a shard: {self!r}")

    @property
    def name(self) -> str:
        """``SPLIT-KKKKK-of-NNNNN``, the stem of its files."""
        return f"{self.split}-{self.index:05d}-of-{self.count:05d}"

    @property
    def episodes(self) -> range:
        return range(self.first, self.first + self.num_episodes)

    def path(self, root: str | Path, table: str) -> Path:
        """``root/table/NAME.parquet``."""
        return Path(root) / table / f"{self.name}.parquet"

    def to_dict(self) -> dict:
        return {"name": self.name, "split": self.split, "first_episode": self.first,
                "num_episodes": self.num_episodes}


def split_sizes(episodes: int) -> dict[str, int]:
    """Episodes per split, ``{"train": n, "validation": n, "test": n}`` (see the module doc)."""
    held_out = episodes // HELD_OUT_DIVISOR
    return {"train": episodes - 2 * held_out, "validation": held_out, "test": held_out}


def plan_shards(episodes: int, episodes_per_shard: int) -> tuple[Shard, ...]:
    """Every shard of a dataset of ``episodes`` episodes, in episode order.

    Raises
    ------
    ValueError
        ``episodes`` or ``episodes_per_shard`` below 1.
    """
    if episodes < 1 or episodes_per_shard < 1:
        raise ValueError(f"episodes ({episodes}) and episodes_per_shard ({episodes_per_shard}) must be >= 1")
    shards = []
    first = 0
    for split, n in split_sizes(episodes).items():
        if n == 0:
            continue
        count = -(-n // episodes_per_shard)  # ceil
        base, extra = divmod(n, count)
        for k in range(count):
            size = base + (k < extra)
            shards.append(Shard(split, k, count, first, size))
            first += size
    return tuple(shards)


def shard_of(shards: tuple[Shard, ...], episode: int) -> Shard:
    """The shard that holds ``episode`` (``shards`` as :func:`plan_shards` gives them)."""
    k = bisect.bisect_right([s.first for s in shards], episode) - 1
    if k < 0 or episode not in shards[k].episodes:
        raise ValueError(f"episode {episode} is in no shard")
    return shards[k]


def legacy_episode_files(root: str | Path, table: str) -> dict[int, Path]:
    """``{episode: file}`` of one table of a schema version 1 or 2 dataset (one file per episode)."""
    folder = Path(root) / table
    out = {}
    if folder.is_dir():
        for path in folder.iterdir():
            m = LEGACY_NAME.match(path.name)
            if m:
                out[int(m.group(1))] = path
    return out
