"""Datasets for other trackers and models: simulated episodes as Parquet tables.

``raytrack dataset MAP ... --out DIR --episodes N`` (or :func:`run_dataset`) simulates
episodes — a map, its anchors, a physically valid trajectory and, per epoch and
anchor, TOA, RSS, LOS/NLOS labels, true distance, first-path excess delay, walls
crossed and every traced path with its Doppler shift — on one machine or a Dask cluster, and writes them as
Parquet shards of many episodes per table, split into train/validation/test
(:mod:`raytrack.datasets.layout`), with ``dataset.json`` (configuration, versions, map
digests, seeds, splits, shards) and a dataset card (``README.md``, with Hugging Face
front matter: one config per table). The same configuration and seed give
byte-identical files whatever the number of workers.

>>> from raytrack.datasets import DatasetConfig, run_dataset, load
>>> run_dataset(DatasetConfig(maps=("office",), episodes=4), "data/office", workers=2)
>>> load("data/office").table("measurements")
>>> ds = load("data/office"); ds.table("truth", ds.split("test"))
"""

from raytrack.datasets.config import DatasetConfig
from raytrack.datasets.load import Dataset, export_episode_csv, load
from raytrack.datasets.runner import Plan, RunSummary, episode_task, plan_dataset, run_dataset

__all__ = ["Dataset", "DatasetConfig", "Plan", "RunSummary", "episode_task", "export_episode_csv", "load",
           "plan_dataset", "run_dataset"]
