"""Dataset runs: determinism across workers on a real Dask cluster, a killed worker, a killed run, bad input."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from raytrack.cli import main
from raytrack.datasets import DatasetConfig, load, run_dataset
from raytrack.datasets.layout import plan_shards
from raytrack.datasets.writer import PARTS_DIR, TEMP_DIR, staged_episodes
from raytrack.errors import InputError, MapError

distributed = pytest.importorskip("distributed")

# 8 episodes in shards of 3, 3 and 2: shards are written while other episodes still run
CFG = DatasetConfig(maps=("office", "lcorridor"), episodes=8, seconds=3.0, seed=5, with_cir=True, episodes_per_shard=3)
SHARDS = plan_shards(CFG.episodes, CFG.episodes_per_shard)


def _done(root: Path) -> set[int]:
    """Episodes staged or in a shard whose episodes file is written."""
    written = {e for s in SHARDS if s.path(root, "episodes").is_file() for e in s.episodes}
    return written | set(staged_episodes(root))


def _files(root: Path) -> dict[str, bytes]:
    """Every file of a dataset folder by relative path (the work folder must be gone)."""
    out = {}
    for path in sorted(Path(root).rglob("*")):
        if path.is_file():
            out[str(path.relative_to(root))] = path.read_bytes()
    return out


def _assert_same(a: Path, b: Path) -> None:
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb), f"file lists differ: {sorted(set(fa) ^ set(fb))[:5]}"
    differ = [k for k in fa if fa[k] != fb[k]]
    assert not differ, f"{len(differ)} files differ in bytes, e.g. {differ[:3]}"


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ref") / "serial"
    s = run_dataset(CFG, root, workers=1)
    assert s.written == CFG.episodes and s.shards_written == len(SHARDS) == 3
    assert not (root / TEMP_DIR).exists() and not (root / PARTS_DIR).exists()
    return root


@pytest.fixture(scope="module")
def client():
    """A real two-process dask.distributed LocalCluster (raytrack dataset's own settings)."""
    from raytrack.datasets.runner import local_cluster

    with local_cluster(2) as cluster:
        assert len(cluster.workers) == 2
        c = distributed.Client(cluster)
        try:
            yield c
        finally:
            c.close()


def test_two_dask_workers_write_the_same_bytes_as_one_process(reference, client, tmp_path):
    s = run_dataset(CFG, tmp_path / "dask", client=client)
    assert s.written == CFG.episodes and s.rows["measurements"] > 0
    _assert_same(reference, tmp_path / "dask")


def test_a_killed_worker_loses_and_duplicates_no_episode(reference, client, tmp_path):
    root = tmp_path / "killed"
    pids = client.run(os.getpid)
    victim = sorted(pids.values())[0]
    killed_at = []

    def kill_after_first_episode() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            done = len(_done(root))
            if done >= 1:
                os.kill(victim, signal.SIGKILL)
                killed_at.append(done)
                return
            time.sleep(0.005)

    watcher = threading.Thread(target=kill_after_first_episode, daemon=True)
    watcher.start()
    s = run_dataset(CFG, root, client=client, retries=2)
    watcher.join(5)
    assert killed_at and killed_at[0] < CFG.episodes, f"the worker was killed after {killed_at} episodes"
    assert victim not in client.run(os.getpid).values(), "the killed worker is gone (the nanny replaced it)"
    assert s.written == CFG.episodes and not s.failed
    _assert_same(reference, root)


def test_cli_on_an_existing_scheduler(reference, client, tmp_path):
    root = tmp_path / "sched"
    argv = ["dataset", "office", "lcorridor", "--out", str(root), "--episodes", str(CFG.episodes), "--seconds", "3",
            "--seed", "5", "--with-cir", "--episodes-per-shard", "3", "--scheduler", client.scheduler.address, "--quiet"]
    assert main(argv) == 0
    _assert_same(reference, root)


def test_failed_episodes_are_reported_and_the_rest_written(tmp_path, monkeypatch):
    import raytrack.datasets.tasks as tasks
    from raytrack.errors import GeometryError, RaytrackError

    real = tasks.simulate_episode

    def flaky(cfg, index, ctx):
        if index == 2:
            raise GeometryError("no free start point")
        return real(cfg, index, ctx)

    small = replace(CFG, episodes=4, with_cir=False, episodes_per_shard=2)  # shards [0, 1] and [2, 3]
    root = tmp_path / "flaky"
    monkeypatch.setattr(tasks, "simulate_episode", flaky)
    with pytest.raises(RaytrackError, match=r"1 of 4 episodes failed \(episode 2: GeometryError: no free start"):
        run_dataset(small, root, workers=1)
    assert load(root, allow_partial=True).episodes == (0, 1), "the shard without a failure is written"
    assert sorted(staged_episodes(root)) == [3], "the other episode of the failed one's shard stays staged"
    monkeypatch.setattr(tasks, "simulate_episode", real)
    s = run_dataset(small, root, workers=1, resume=True)
    assert (s.written, s.already_done, s.shards_written) == (1, 3, 1)
    assert load(root).episodes == (0, 1, 2, 3) and not (root / PARTS_DIR).exists()


def test_resume_after_the_run_is_killed(reference, tmp_path):
    root = tmp_path / "resumed"
    cmd = [sys.executable, "-m", "raytrack", "dataset", "office", "lcorridor", "--out", str(root),
           "--episodes", str(CFG.episodes), "--seconds", "3", "--seed", "5", "--with-cir", "--episodes-per-shard", "3",
           "--workers", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        # past the first shard (3 episodes), inside the second
        while len(_done(root)) < 4 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.005)
        assert proc.poll() is None, f"the run ended before it could be killed: {proc.stderr.read().decode()[-500:]}"
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    done_before = _done(root)
    assert 4 <= len(done_before) < CFG.episodes, f"{len(done_before)} episodes done at the kill"
    tables = [p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")]
    for table in tables:
        for path in (root / table).glob("*.parquet"):
            pq.read_table(path)  # every file in place is whole
    for folder in staged_episodes(root).values():
        for path in folder.iterdir():
            pq.read_table(path)
    # the episodes file is moved last: a shard listed there has all its tables
    for s in SHARDS:
        if s.path(root, "episodes").is_file():
            assert all(s.path(root, t).is_file() for t in tables), f"shard {s.name} listed but not complete"
    first = SHARDS[0]
    assert first.path(root, "episodes").is_file(), "the first shard was written before the kill"
    inodes = {t: os.stat(first.path(root, t)).st_ino for t in tables}
    s = run_dataset(CFG, root, workers=1, resume=True)
    assert s.written == CFG.episodes - len(done_before), "a staged or written episode was recomputed"
    assert {t: os.stat(first.path(root, t)).st_ino for t in tables} == inodes, "a written shard was rewritten"
    assert load(root).episodes == tuple(range(CFG.episodes))
    assert not (root / TEMP_DIR).exists() and not (root / PARTS_DIR).exists(), "temporary files left behind"
    _assert_same(reference, root)


def test_resume_redoes_a_shard_written_for_some_tables_only(reference, tmp_path):
    """Killed while writing a shard: its episodes file (written last) is missing, and a temporary file is left."""
    import shutil

    root = tmp_path / "cut"
    shutil.copytree(reference, root)
    victim = SHARDS[1]
    victim.path(root, "episodes").unlink()
    leftover = victim.path(root, "paths").parent / f".{victim.name}.parquet.abc123.tmp"  # atomic_file's temporary
    leftover.write_bytes(b"PAR1 half a file")
    with pytest.raises(InputError, match=r"3 of 8 episodes missing \(first \[3, 4, 5\]\)"):
        load(root)
    s = run_dataset(CFG, root, workers=1, resume=True)
    assert (s.already_done, s.written, s.shards_written) == (5, 3, 1), s
    assert not leftover.exists(), "the cut temporary file was left in the table folder"
    _assert_same(reference, root)


def test_rerun_of_a_finished_dataset_writes_nothing(reference):
    s = run_dataset(CFG, reference, workers=1)
    assert s.written == 0 and s.already_done == CFG.episodes


def test_bad_input_gives_one_line_errors(reference, tmp_path, capsys):
    base = ["dataset", "office", "--episodes", "2", "--seconds", "2", "--workers", "1", "--quiet"]
    cases = {
        "unknown map": (["dataset", "atlantis", "--out", str(tmp_path / "a"), "--episodes", "2"], "unknown map 'atlantis'"),
        "no episodes": (["dataset", "office", "--out", str(tmp_path / "b"), "--episodes", "0"], "episodes must be"),
        "not a folder": (base + ["--out", str(Path(__file__)) + "/sub"], "cannot write the dataset folder"),
        "foreign folder": (base + ["--out", str(Path(__file__).parent)], "holds no dataset.json"),
        "other config": (base + ["--out", str(reference)], "another configuration"),
        "other config, resume": (base + ["--out", str(reference), "--resume"], "another configuration"),
        "nothing to resume": (base + ["--out", str(tmp_path / "c"), "--resume"], "no dataset to resume"),
        "bad order": (base + ["--out", str(tmp_path / "d"), "--max-order", "9"], "max_order"),
        "bad shard size": (base + ["--out", str(tmp_path / "e"), "--episodes-per-shard", "0"], "episodes_per_shard"),
        "bad licence": (base + ["--out", str(tmp_path / "f"), "--license", "CC BY"], "licence identifier"),
    }
    for name, (argv, message) in cases.items():
        assert main(argv) == 2, name
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err, f"{name}: {err!r}"
    assert not (tmp_path / "a").exists() and not (tmp_path / "c").exists(), "a failed plan made no folder"


def test_unwritable_folder(tmp_path):
    # a folder below a regular file can be written by nobody, root included
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder\n")
    with pytest.raises(InputError, match="cannot write the dataset folder"):
        run_dataset(replace(CFG, episodes=1), blocker / "ds", workers=1)
    assert blocker.read_text() == "not a folder\n"
    if os.name == "posix" and os.geteuid() != 0:  # permissions bind everyone else too
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(InputError, match="cannot write"):
                run_dataset(replace(CFG, episodes=1), ro, workers=1)
        finally:
            ro.chmod(0o700)


def test_overwrite_replaces_a_dataset_of_another_config(tmp_path):
    root = tmp_path / "ow"
    run_dataset(replace(CFG, episodes=3, maps=("lcorridor",), with_cir=True), root, workers=1)
    small = replace(CFG, episodes=2, maps=("shoebox",), with_cir=False)
    with pytest.raises(InputError, match="another configuration"):
        run_dataset(small, root, workers=1)
    s = run_dataset(small, root, workers=1, overwrite=True)
    assert s.written == 2
    assert not (root / "cir").exists() and load(root).episodes == (0, 1)
    with pytest.raises(MapError):
        run_dataset(replace(small, maps=("nowhere.glb",)), root, workers=1, overwrite=True)


def test_progress_bar_shows_rate_and_eta(tmp_path, monkeypatch):
    import io

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    run_dataset(replace(CFG, episodes=3, maps=("shoebox",), with_cir=False), tmp_path / "bar", workers=1,
                progress=True)
    text = term.getvalue()
    assert "3/3" in text and "rows/s" in text, text[-300:]
    assert re.search(r"\d(episode/s|s/episode)", text) and re.search(r"<\d\d:\d\d", text), text[-300:]


def test_second_run_on_a_folder_is_refused_and_a_killed_holder_leaves_no_lock(tmp_path):
    from raytrack.datasets.writer import dataset_lock

    small = replace(CFG, maps=("shoebox",), episodes=2, with_cir=False)
    out = tmp_path / "ds"
    with dataset_lock(out):  # a live run holds the folder
        with pytest.raises(InputError, match="being written by another raytrack dataset run"):
            run_dataset(small, out, workers=1)
    # a holder killed with SIGKILL: the kernel drops its flock, the next run goes ahead
    holder = subprocess.Popen([sys.executable, "-c",
                               "import sys, time; from raytrack.datasets.writer import dataset_lock\n"
                               "with dataset_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(60)\n",
                               str(out)], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(InputError, match="being written by another"):
        run_dataset(small, out, workers=1)
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=10)
    summary = run_dataset(small, out, workers=1)
    assert summary.written == 2


def test_resume_redoes_a_shard_whose_file_was_truncated(tmp_path):
    small = replace(CFG, maps=("shoebox",), episodes=5, with_cir=False, episodes_per_shard=2)  # shards of 2, 2, 1
    out = tmp_path / "ds"
    run_dataset(small, out, workers=1)
    victim = plan_shards(5, 2)[1].path(out, "measurements")
    whole = victim.read_bytes()
    victim.write_bytes(whole[: len(whole) // 2])  # a crash or a full disk cut it
    summary = run_dataset(small, out, workers=1, resume=True)
    assert (summary.already_done, summary.written) == (3, 2), summary
    assert pq.read_table(victim).num_rows > 0
    assert victim.read_bytes() == whole, "the redone shard differs from the first run's (determinism)"


def test_resume_redoes_a_staged_episode_that_is_not_whole(tmp_path, monkeypatch):
    import raytrack.datasets.tasks as tasks
    from raytrack.errors import GeometryError, RaytrackError

    small = replace(CFG, maps=("shoebox",), episodes=2, with_cir=False)  # one shard of both
    out = tmp_path / "ds"
    real = tasks.simulate_episode

    def fail_second(cfg, index, ctx):
        if index == 1:
            raise GeometryError("stop here")
        return real(cfg, index, ctx)

    monkeypatch.setattr(tasks, "simulate_episode", fail_second)
    with pytest.raises(RaytrackError, match="1 of 2 episodes failed"):
        run_dataset(small, out, workers=1)
    monkeypatch.setattr(tasks, "simulate_episode", real)
    part = staged_episodes(out)[0] / "paths.parquet"
    part.write_bytes(part.read_bytes()[:-20])  # its footer cut
    s = run_dataset(small, out, workers=1, resume=True)
    assert (s.already_done, s.written) == (0, 2), "the cut staged episode is recomputed"
    assert load(out).table("paths", [0]).num_rows > 0


def test_a_refused_folder_is_left_as_it_was(tmp_path):
    other = tmp_path / "notes"
    other.mkdir()
    (other / "todo.txt").write_text("mine\n")
    with pytest.raises(InputError, match="not empty"):
        run_dataset(replace(CFG, episodes=1), other, workers=1)
    assert sorted(p.name for p in other.iterdir()) == ["todo.txt"]


def test_wall_model_and_allow_outside_reach_the_maps(tmp_path, capsys):
    """``--wall-model`` and ``--allow-outside`` as trace and simulate take them: recorded, and applied to every map."""
    import json

    out = tmp_path / "thin"
    argv = ["dataset", "office", "--out", str(out), "--episodes", "1", "--seconds", "1", "--workers", "1", "--quiet"]
    assert main([*argv, "--wall-model", "thin", "--allow-outside"]) == 0, capsys.readouterr().err
    config = json.loads((out / "dataset.json").read_text())["config"]
    assert config["wall_model"] == "thin" and config["allow_outside"] is True
    from raytrack.datasets.episode import load_context

    ctx = load_context("office", DatasetConfig.from_dict(config))
    assert ctx.building.wall_model == "thin" and ctx.building.allow_outside
    assert load_context("office", replace(CFG, maps=("office",))).building.wall_model != "thin"
    with pytest.raises(InputError, match="wall_model"):
        replace(CFG, wall_model="hollow")
