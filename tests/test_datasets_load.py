"""Reading datasets back: load(), the CSV export through `raytrack track`, and readers without raytrack."""

from __future__ import annotations

import csv
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from raytrack.cli import main
from raytrack.datasets import DatasetConfig, export_episode_csv, load, run_dataset
from raytrack.datasets.layout import plan_shards
from raytrack.errors import InputError
from raytrack.tracking.csvio import read_anchors, read_measurements

CFG = DatasetConfig(maps=("office",), episodes=3, seconds=6.0, seed=3, episodes_per_shard=1)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("load") / "ds"
    run_dataset(CFG, path, workers=1)
    return path


def test_load_gives_every_table_in_episode_order(root):
    ds = load(root)
    assert ds.episodes == (0, 1, 2) and ds.config["seed"] == 3
    T, M = CFG.num_epochs, 6
    m = ds.table("measurements")
    assert m.num_rows == CFG.episodes * T * M
    ep = m.column("episode").to_numpy()
    assert np.all(np.diff(ep) >= 0) and set(ep) == {0, 1, 2}
    one = ds.episode(1)
    assert set(one) == set(ds.tables) and one["truth"].num_rows == T
    assert ds.table("truth", [2], columns=["x_m"]).column_names == ["x_m"]
    with pytest.raises(InputError, match="no table 'cir'"):
        ds.table("cir")
    with pytest.raises(InputError, match="not complete"):
        ds.table("truth", [7])


def test_load_refuses_a_partial_dataset_unless_asked(root, tmp_path):
    import shutil

    part = tmp_path / "part"
    shutil.copytree(root, part)
    # as if killed while writing the shard of episode 1: its other tables are there, not its episodes file
    plan_shards(CFG.episodes, CFG.episodes_per_shard)[1].path(part, "episodes").unlink()
    with pytest.raises(InputError, match="1 of 3 episodes missing"):
        load(part)
    assert load(part, allow_partial=True).episodes == (0, 2)


def test_csv_export_reads_back_exactly_and_tracks(root, tmp_path):
    ds = load(root)
    files = export_episode_csv(root, 1, tmp_path / "csv")
    a = read_anchors(files["anchors"], default_z_m=0.0)
    meas = read_measurements(files["measurements"], a.ids)
    anchors = ds.table("anchors", [1])
    m = ds.table("measurements", [1])
    T, M = CFG.num_epochs, anchors.num_rows
    assert a.ids == tuple(anchors.column("anchor_id").to_pylist())
    np.testing.assert_array_equal(a.positions_m[:, 0], anchors.column("x_m").to_numpy())
    np.testing.assert_array_equal(meas.times_s, ds.table("truth", [1]).column("time_s").to_numpy())
    # exact round trip, NaN (missing) included
    np.testing.assert_array_equal(meas.toa_s, m.column("toa_s").to_numpy().reshape(T, M))
    np.testing.assert_array_equal(meas.rss_dbm, m.column("rss_dbm").to_numpy().reshape(T, M))

    est = tmp_path / "est.csv"
    argv = ["track", "--map", "office", "--anchors", str(files["anchors"]), "--measurements",
            str(files["measurements"]), "--out", str(est), "--filter", "ekf"]
    assert main(argv) == 0
    with open(est, newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(files["truth"], newline="") as fh:
        truth = list(csv.DictReader(fh))
    assert len(rows) == len(truth) == T
    err = np.hypot([float(r["x_m"]) - float(t["x_m"]) for r, t in zip(rows, truth)],
                   [float(r["y_m"]) - float(t["y_m"]) for r, t in zip(rows, truth)])
    rmse = float(np.sqrt(np.mean(err[10:] ** 2)))  # after the filter has converged
    # UWB TOA (500 MHz) with six anchors tracks to decimetres; a unit or id mix-up gives metres
    assert rmse < 1.0, f"EKF on the exported episode: RMSE {rmse:.2f} m"


def test_readable_without_raytrack(root):
    """pyarrow alone (what pandas and polars build on) reads the tables; raytrack is blocked."""
    script = textwrap.dedent(f"""
        import sys
        sys.modules["raytrack"] = None  # any import of raytrack now fails
        import pyarrow.dataset as pads, pyarrow.compute as pc
        meas = pads.dataset({str(root / 'measurements')!r}, format="parquet").to_table()
        paths = pads.dataset({str(root / 'paths')!r}, format="parquet").to_table(filter=pc.field("episode") == 2)
        field = meas.schema.field("toa_s")
        print(meas.num_rows, paths.num_rows, set(paths.column("episode").to_pylist()), field.metadata[b"unit"].decode())
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-800:]
    n_meas, n_paths, eps, unit = out.stdout.split(maxsplit=3)
    ds = load(root)
    assert int(n_meas) == ds.table("measurements").num_rows
    assert int(n_paths) == ds.table("paths", [2]).num_rows and eps == "{2}" and unit.strip() == "s"


def test_pandas_and_duckdb_read_it(root):
    pd = pytest.importorskip("pandas")
    meas = pd.read_parquet(root / "measurements")
    assert len(meas) == CFG.episodes * CFG.num_epochs * 6 and str(meas["episode"].dtype) == "int32"
    duckdb = pytest.importorskip("duckdb")
    n = duckdb.sql(f"SELECT count(*) FROM '{root}/truth/*.parquet' WHERE episode = 1").fetchall()[0][0]
    assert n == CFG.num_epochs


def test_missing_values_are_arrow_nulls_that_duckdb_counts(tmp_path):
    duckdb = pytest.importorskip("duckdb")
    import pyarrow.parquet as pq

    from raytrack.datasets import DatasetConfig, run_dataset

    root = tmp_path / "ds"
    run_dataset(DatasetConfig(maps=("office",), episodes=1, seconds=3.0, seed=3), root, workers=1)
    (path,) = (root / "measurements").glob("*.parquet")
    table = pq.read_table(path)
    undetected = int((~table.column("detected").to_numpy(zero_copy_only=False)).sum())
    assert undetected > 0, "the walk detects every link: this test needs a map with blocked links"
    assert table.column("toa_s").null_count == undetected
    con = duckdb.connect()
    nulls = con.execute(f"select count(*) from '{path}' where toa_s is null").fetchone()[0]
    mean = con.execute(f"select avg(toa_s) from '{path}'").fetchone()[0]
    assert nulls == undetected and mean == mean, (nulls, mean)  # avg skips nulls: a number, not NaN
