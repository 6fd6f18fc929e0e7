"""Dataset layout: splits and shards, one row group per episode, dictionary columns, the card's front matter."""

from __future__ import annotations

import fnmatch
import json
import shutil

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from raytrack.datasets import DatasetConfig, load, run_dataset
from raytrack.datasets.integrity import shard_is_whole
from raytrack.datasets.layout import SPLITS, plan_shards, shard_of, split_sizes
from raytrack.datasets.schema import COLUMNS, LABEL, schema
from raytrack.datasets.writer import WRITE_OPTIONS
from raytrack.errors import InputError

# 12 episodes: train 0-9 in shards of 4, 3, 3; validation 10; test 11
CFG = DatasetConfig(maps=("office", "lcorridor"), episodes=12, seconds=1.0, seed=2, episodes_per_shard=4,
                    license="apache-2.0")


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("layout") / "ds"
    run_dataset(CFG, root, workers=1)
    return load(root)


@settings(max_examples=200, deadline=None)
@given(episodes=st.integers(1, 3000), per_shard=st.integers(1, 300))
def test_shards_cover_every_episode_once_in_order(episodes, per_shard):
    shards = plan_shards(episodes, per_shard)
    flat = [e for s in shards for e in s.episodes]
    assert flat == list(range(episodes)), "shards are consecutive and cover every episode once"
    sizes = split_sizes(episodes)
    assert sizes["validation"] == sizes["test"] == episodes // 10 and sum(sizes.values()) == episodes
    for split in SPLITS:
        mine = [s for s in shards if s.split == split]
        assert sum(s.num_episodes for s in mine) == sizes[split]
        assert [s.index for s in mine] == list(range(len(mine))) and all(s.count == len(mine) for s in mine)
        if mine:
            n = [s.num_episodes for s in mine]
            assert max(n) <= per_shard and max(n) - min(n) <= 1, f"{split}: uneven shards {n}"
            assert len(mine) == -(-sizes[split] // per_shard), "no more shards than needed"
    assert len({s.name for s in shards}) == len(shards)
    for e in {0, episodes - 1, episodes // 2}:
        assert e in shard_of(shards, e).episodes


def test_config_refuses_bad_shard_sizes_and_licences():
    with pytest.raises(InputError, match="episodes_per_shard"):
        DatasetConfig(maps=("office",), episodes=2, episodes_per_shard=0)
    with pytest.raises(InputError, match="licence identifier"):
        DatasetConfig(maps=("office",), episodes=2, license="CC BY 4.0")


def test_files_are_shards_with_one_row_group_per_episode(ds):
    shards = plan_shards(CFG.episodes, CFG.episodes_per_shard)
    assert [(s.name, s.num_episodes) for s in shards] == [
        ("train-00000-of-00003", 4), ("train-00001-of-00003", 3), ("train-00002-of-00003", 3),
        ("validation-00000-of-00001", 1), ("test-00000-of-00001", 1)]
    manifest = json.loads((ds.root / "dataset.json").read_text())
    assert manifest["shards"] == [s.to_dict() for s in shards]
    assert [e["split"] for e in manifest["episodes"]] == ["train"] * 10 + ["validation", "test"]
    assert ds.split("train") == tuple(range(10)) and ds.split("validation") == (10,) and ds.split("test") == (11,)
    for table in ds.tables:
        assert sorted(p.name for p in (ds.root / table).iterdir()) == sorted(f"{s.name}.parquet" for s in shards)
        for s in shards:
            f = pq.ParquetFile(s.path(ds.root, table), page_checksum_verification=True)
            assert f.metadata.num_row_groups == s.num_episodes
            for k, e in enumerate(s.episodes):
                got = set(f.read_row_group(k, columns=["episode"]).column("episode").to_pylist())
                assert got == {e}, f"{table} {s.name} row group {k} holds episodes {got}, not {e}"
            # readers that take a whole file at once, or in batches (Hugging Face datasets), read every shard
            assert f.read().num_rows == sum(b.num_rows for b in f.iter_batches(batch_size=7)) == f.metadata.num_rows
    assert all(shard_is_whole(ds.root, s, ds.tables) for s in shards)


def test_string_columns_are_arrow_dictionaries_and_parquet_dictionary_pages(ds):
    labels = {(t, c.name) for t, cols in COLUMNS.items() for c in cols if c.type == LABEL}
    assert labels == {("episodes", "map"), ("episodes", "map_sha256"), ("episodes", "trajectory"),
                      ("anchors", "anchor_id"), ("measurements", "anchor_id"), ("paths", "anchor_id"),
                      ("cir", "anchor_id")}
    assert not [(t, c.name) for t, cols in COLUMNS.items() for c in cols if c.type == pa.string()], \
        "every top-level string column is a dictionary"
    manifest = ds.manifest
    for table, name in sorted(labels) + [("paths", "materials")]:
        if table not in ds.tables:
            continue
        path = next((ds.root / table).glob("train-*.parquet"))
        meta = pq.read_metadata(path)
        leaf = "materials.list.element" if name == "materials" else name
        col = next(meta.row_group(0).column(i) for i in range(meta.num_columns)
                   if meta.row_group(0).column(i).path_in_schema == leaf)
        assert "RLE_DICTIONARY" in col.encodings, f"{table}.{name}: encodings {col.encodings}"
    anchors = ds.table("anchors", [0]).column("anchor_id")
    office = next(m for m in manifest["maps"] if m["name"] == "office")
    assert anchors.type == LABEL and anchors.chunk(0).dictionary.to_pylist() == list(office["anchors"]), \
        "anchor_id's dictionary is the map's anchor list"
    pd = pytest.importorskip("pandas")
    meas = pd.read_parquet(ds.root / "measurements")
    assert isinstance(meas["anchor_id"].dtype, pd.CategoricalDtype)
    assert set(meas["anchor_id"].astype(str)) == set(ds.table("measurements").column("anchor_id").to_pylist())


def test_duckdb_counts_undetected_links_over_every_shard(ds):
    duckdb = pytest.importorskip("duckdb")
    m = ds.table("measurements", columns=["detected", "toa_s", "anchor_id"])
    undetected = m.num_rows - sum(m.column("detected").to_pylist())
    assert undetected > 0, "every link detected: this test needs blocked links"
    con = duckdb.connect()
    glob = f"{ds.root}/measurements/*.parquet"
    nulls, rows, ids = con.execute(f"select count(*) filter (where toa_s is null), count(*), "
                                   f"count(distinct anchor_id) from '{glob}'").fetchone()
    assert (nulls, rows) == (undetected, m.num_rows)
    assert ids == len(set(m.column("anchor_id").to_pylist())), "anchor ids read as strings"
    per_split = dict(con.execute(f"select split_part(parse_filename(filename, true), '-', 1), count(distinct "
                                 f"episode) from read_parquet('{glob}', filename=true) group by 1").fetchall())
    assert per_split == {"train": 10, "validation": 1, "test": 1}


def test_front_matter_has_one_config_per_table_with_split_globs(ds):
    yaml = pytest.importorskip("yaml")
    text = (ds.root / "README.md").read_text(encoding="utf-8")
    assert text.startswith("---\n")
    meta = yaml.safe_load(text.split("---\n")[1])
    assert meta["license"] == "apache-2.0" and "office" in meta["pretty_name"]
    configs = {c["config_name"]: c for c in meta["configs"]}
    assert list(configs) == list(ds.tables), "one config per table: tables of different schemas never merge"
    assert [c for c in configs if configs[c].get("default")] == ["measurements"]
    files = sorted(str(p.relative_to(ds.root)) for p in ds.root.rglob("*.parquet"))
    for table, c in configs.items():
        splits = {d["split"]: d["path"] for d in c["data_files"]}
        assert list(splits) == list(SPLITS)
        for split, pattern in splits.items():
            matched = [f for f in files if fnmatch.fnmatch(f, pattern)]
            want = [f"{table}/{s.name}.parquet" for s in plan_shards(CFG.episodes, CFG.episodes_per_shard)
                    if s.split == split]
            assert matched == want, f"{table} {split}: {pattern} matches {matched}"
    one = load(run_dataset(DatasetConfig(maps=("shoebox",), episodes=3, seconds=1.0), ds.root.parent / "small",
                           workers=1).root)
    meta = yaml.safe_load((one.root / "README.md").read_text(encoding="utf-8").split("---\n")[1])
    assert [[d["split"] for d in c["data_files"]] for c in meta["configs"]] == [["train"]] * len(one.tables), \
        "a split without episodes is not listed"


def test_a_shard_missing_a_row_group_or_cut_is_not_whole(ds, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(ds.root, root)
    s = plan_shards(CFG.episodes, CFG.episodes_per_shard)[1]
    path = s.path(root, "truth")
    table = pq.read_table(path)
    short = table.filter(pa.compute.not_equal(table.column("episode"), s.first))  # as if an episode were lost
    with pq.ParquetWriter(path, schema("truth"), **WRITE_OPTIONS) as w:
        for e in s.episodes[1:]:
            w.write_table(short.filter(pa.compute.equal(short.column("episode"), e)))
    assert not shard_is_whole(root, s, ds.tables)
    shutil.copy(s.path(ds.root, "truth"), path)
    assert shard_is_whole(root, s, ds.tables)
    cut = s.path(root, "paths")
    cut.write_bytes(cut.read_bytes()[:-100])
    assert not shard_is_whole(root, s, ds.tables)
    assert shard_is_whole(root, plan_shards(CFG.episodes, CFG.episodes_per_shard)[0], ds.tables)


def test_reading_episodes_across_shards_keeps_the_order_asked(ds):
    t = ds.table("truth", [11, 3, 4, 0], columns=["episode", "epoch"])
    ep = t.column("episode").to_pylist()
    n = CFG.num_epochs
    assert ep == [11] * n + [3] * n + [4] * n + [0] * n
    assert ds.table("episodes").column("episode").to_pylist() == list(range(CFG.episodes))
