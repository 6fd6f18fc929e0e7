"""Dataset tables: schema and units as documented, and the physics of every row."""

from __future__ import annotations

import hashlib
import json
import re

import numpy as np
import pyarrow.parquet as pq
import pytest

from raytrack.channel.cir import pulse_shape
from raytrack.channel.toa import causality_margin_s
from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.datasets import DatasetConfig, load, run_dataset
from raytrack.datasets.schema import COLUMNS, NO_UNIT, SCHEMA_VERSION, schema
from raytrack.datasets.layout import plan_shards
from raytrack.datasets.tables import CIR_ROLLOFF
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.em.interactions import DIFFRACTION
from raytrack.tracing import REFLECTION, TRANSMISSION, TraceConfig, Tracer

MAPS = ("office", "lcorridor", "shoebox")
CFG = DatasetConfig(maps=MAPS, episodes=6, seconds=4.0, rate_hz=10.0, min_anchors=3, with_cir=True, seed=11,
                    episodes_per_shard=4)


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("tables") / "ds"
    run_dataset(CFG, root, workers=1)
    return load(root)


@pytest.fixture(scope="module")
def plans():
    return {name: floor_plan(load_building(name)) for name in MAPS}


def _np(table, *names):
    return [table.column(n).to_numpy(zero_copy_only=False) for n in names]


# Unit implied by a column-name suffix (the house convention), longest suffix first.
_SUFFIX_UNITS = (("_m_s2", "m/s^2"), ("_m_s", "m/s"), ("_dbm", "dBm"), ("_db", "dB"), ("_hz", "Hz"),
                 ("_rad", "rad"), ("_s", "s"), ("_m", "m"))


def test_files_carry_the_documented_schema_with_units(ds):
    shards = plan_shards(CFG.episodes, CFG.episodes_per_shard)
    assert [s.num_episodes for s in shards] == [3, 3]
    for table in ds.tables:
        files = sorted((ds.root / table).iterdir())
        assert files == [s.path(ds.root, table) for s in shards], f"{table}: files {[p.name for p in files]}"
        for path in files:
            got = pq.read_schema(path)
            assert got.equals(schema(table), check_metadata=True), f"{path}: schema differs from schema({table!r})"
        for c in COLUMNS[table]:
            f = schema(table).field(c.name)
            assert f.metadata[b"unit"].decode() == c.unit and f.metadata[b"description"].decode(), c.name
            for suffix, unit in _SUFFIX_UNITS:
                if c.name.endswith(suffix):
                    assert c.unit == unit, f"{table}.{c.name}: unit {c.unit!r}, the name says {unit!r}"
                    break
            else:
                assert c.unit in (NO_UNIT, "1"), f"{table}.{c.name}: unit {c.unit!r} without a unit suffix"


def test_card_documents_every_column_with_its_unit(ds):
    card = (ds.root / "README.md").read_text(encoding="utf-8")
    for table in ds.tables:
        section = card.split(f"### `{table}`", 1)[1].split("###", 1)[0]
        rows = dict(re.findall(r"^\| `([a-z0-9_]+)` \| [^|]+ \| ([^|]+) \|", section, re.MULTILINE))
        expected = {c.name: c.unit for c in COLUMNS[table]}
        assert {k: v.strip() for k, v in rows.items()} == expected, f"card table of {table} differs from the schema"


def test_manifest_records_config_versions_map_digests_and_seeds(ds):
    m = json.loads((ds.root / "dataset.json").read_text())
    assert m["schema_version"] == SCHEMA_VERSION
    assert DatasetConfig.from_dict(m["config"]) == CFG
    from raytrack.catalog import resolve_map

    for entry in m["maps"]:
        mesh = resolve_map(entry["map"])
        sidecar = mesh.with_suffix(".toml")
        assert entry["files"][mesh.name] == hashlib.sha256(mesh.read_bytes()).hexdigest()
        assert entry["files"][sidecar.name] == hashlib.sha256(sidecar.read_bytes()).hexdigest()
    shoebox = next(e for e in m["maps"] if e["map"] == "shoebox")
    assert any(k.startswith("meshes/") for k in shoebox["files"]), "the PLY files a Mitsuba scene references"
    assert [e["seed"] for e in m["episodes"]] == [{"entropy": 11, "spawn_key": [i]} for i in range(CFG.episodes)]
    assert [e["map"] for e in m["episodes"]] == [MAPS[i % 3] for i in range(CFG.episodes)]


def test_truth_is_walkable_within_bounds(ds, plans):
    eps = ds.table("episodes").to_pylist()
    assert {e["trajectory"].split(":")[0] for e in eps} <= {"random-walk", "waypoints"}
    for e in eps:
        t = ds.table("truth", [e["episode"]])
        epoch, time_s, x, y, vx, vy, speed = _np(t, "epoch", "time_s", "x_m", "y_m", "vx_m_s", "vy_m_s", "speed_m_s")
        np.testing.assert_array_equal(time_s, epoch / CFG.rate_hz)
        xy = np.column_stack([x, y])
        plan = plans[e["map"]]
        inside = plan.contains(xy)
        assert inside.all(), f"episode {e['episode']}: {np.sum(~inside)} truth positions not in free space"
        crossing = plan.crosses_wall(xy[:-1], xy[1:])
        assert not crossing.any(), f"episode {e['episode']}: steps {np.flatnonzero(crossing)} cross a wall"
        v_step = np.linalg.norm(np.diff(xy, axis=0), axis=1) * CFG.rate_hz
        tol = 1e-9 * CFG.v_max_m_s
        assert speed.max() <= CFG.v_max_m_s + tol, f"episode {e['episode']}: speed {speed.max():.6f} > v_max"
        assert v_step.max() <= CFG.v_max_m_s + 1e-6, f"episode {e['episode']}: step speed {v_step.max():.6f}"
        acc = np.linalg.norm(np.diff(np.column_stack([vx, vy]), axis=0), axis=1) * CFG.rate_hz
        assert acc.max() <= CFG.a_max_m_s2 * (1 + 1e-9), f"episode {e['episode']}: |a| {acc.max():.4f} > a_max"
        assert e["max_speed_m_s"] <= CFG.v_max_m_s + tol and e["num_epochs"] == len(t)
        assert CFG.min_speed_m_s * 0.5 <= e["speed_m_s"] <= CFG.v_max_m_s


def test_measurements_obey_causality_and_match_geometry(ds):
    margin = causality_margin_s(CFG.radio.bandwidth_hz)
    for e in ds.episodes:
        a = ds.table("anchors", [e])
        t = ds.table("truth", [e])
        m = ds.table("measurements", [e])
        M = a.num_rows
        assert CFG.min_anchors <= M and m.num_rows == t.num_rows * M
        toa, dist, los, det, bias, excess, walls = _np(m, "toa_s", "distance_m", "los", "detected", "nlos_bias_s",
                                                      "first_path_excess_delay_s", "walls_crossed")
        anchors = np.column_stack(_np(a, "x_m", "y_m", "z_m"))
        truth = np.column_stack(_np(t, "x_m", "y_m", "z_m"))
        d_true = np.linalg.norm(truth[:, None, :] - anchors[None, :, :], axis=2).ravel()
        np.testing.assert_allclose(dist, d_true, rtol=0, atol=1e-9, err_msg="distance_m vs truth and anchors")
        np.testing.assert_array_equal(det, np.isfinite(toa))
        ok = los & det
        assert ok.sum() > 0, f"episode {e}: no detected LOS link to test"
        early = dist[det] / C - margin - toa[det]
        assert early.max() <= 0, (f"episode {e}: TOA {early.max() * 1e9:.3f} ns earlier than d/c − "
                                  f"{margin * 1e9:.2f} ns")
        np.testing.assert_allclose(bias[det], toa[det] - dist[det] / C, rtol=0, atol=1e-18)
        assert np.all(excess[los] == pytest.approx(0.0, abs=1e-15)), "LOS links start with the direct path"
        assert np.all(walls[los] == 0) and np.all(excess[np.isfinite(excess)] >= -1e-15)


def test_paths_are_consistent_with_the_measurements(ds):
    seen_codes: set = set()
    for e in ds.episodes:
        p = ds.table("paths", [e])
        m = ds.table("measurements", [e])
        M = ds.table("anchors", [e]).num_rows
        epoch, anchor, rank, delay, excess, length, re_, im_, pdb, order, ntx, los = _np(
            p, "epoch", "anchor_index", "path", "delay_s", "excess_delay_s", "length_m", "gain_re", "gain_im",
            "power_db", "order", "num_transmissions", "los")
        np.testing.assert_allclose(delay, length / C + excess, rtol=1e-12, atol=0, err_msg="delay = L/c + excess")
        np.testing.assert_allclose(pdb, 10 * np.log10(re_**2 + im_**2), rtol=0, atol=1e-9)
        link = epoch.astype(np.int64) * M + anchor
        assert np.all(np.diff(link) >= 0), "rows ordered by (epoch, anchor)"
        same = np.diff(link) == 0
        assert np.all(np.diff(delay)[same] >= 0), "delays non-decreasing within a link"
        np.testing.assert_array_equal(rank[1:][same], rank[:-1][same] + 1)
        assert np.all(rank[1:][~same] == 0) and (len(rank) == 0 or rank[0] == 0)
        dist, n_paths, excess_m, los_m = _np(m, "distance_m", "num_paths", "first_path_excess_delay_s", "los")
        np.testing.assert_array_equal(np.bincount(link, minlength=m.num_rows), n_paths)
        assert np.all(length >= dist[link] - 1e-9), "no path is shorter than the straight line"
        np.testing.assert_allclose(length[los], dist[link[los]], rtol=0, atol=1e-9)
        # Friis for isotropic antennas: |a| = λ / (4π d) on the direct path (eq. of the field stage)
        lam = C / ds.table("episodes", [e]).column("frequency_hz")[0].as_py()
        np.testing.assert_allclose(np.hypot(re_, im_)[los], lam / (4 * np.pi * length[los]), rtol=1e-6)
        # angles of the direct path: departure along anchor → target, arrival pointing back
        t = ds.table("truth", [e])
        a = ds.table("anchors", [e])
        d = (np.column_stack(_np(t, "x_m", "y_m", "z_m"))[epoch[los]]
             - np.column_stack(_np(a, "x_m", "y_m", "z_m"))[anchor[los]])
        theta, phi = np.arccos(d[:, 2] / np.linalg.norm(d, axis=1)), np.arctan2(d[:, 1], d[:, 0])
        aod_t, aod_p, aoa_t, aoa_p = (v[los] for v in _np(p, "aod_theta_rad", "aod_phi_rad", "aoa_theta_rad",
                                                          "aoa_phi_rad"))
        np.testing.assert_allclose(aod_t, theta, atol=1e-9)
        np.testing.assert_allclose(aoa_t, np.pi - theta, atol=1e-9)
        np.testing.assert_allclose(np.cos(aod_p - phi), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.cos(aoa_p - phi), -1.0, atol=1e-12)
        first = np.full(m.num_rows, np.nan)
        starts = np.flatnonzero(np.r_[True, ~same]) if len(link) else np.zeros(0, int)
        first[link[starts]] = delay[starts]
        np.testing.assert_allclose(excess_m, first - dist / C, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(los_m, np.bincount(link[los], minlength=m.num_rows) > 0)
        kinds = p.column("interactions").to_pylist()
        codes = {c for k in kinds for c in k}
        assert codes <= {1, 4, 8}, \
            f"episode {e}: interaction codes {sorted(codes)} (Sionna RT: 1 SPECULAR, 4 REFRACTION, 8 DIFFRACTION)"
        seen_codes |= codes
        counts = np.array([[k.count(REFLECTION) + k.count(DIFFRACTION), k.count(TRANSMISSION), len(k)]
                           for k in kinds]).reshape(-1, 3)
        np.testing.assert_array_equal(counts[:, 0], order, err_msg="order = number of reflections and diffractions")
        diffracted = np.array([DIFFRACTION in k for k in kinds], dtype=bool)
        assert np.all(ntx[diffracted] == 0), "walls are opaque to diffracted paths"
        np.testing.assert_array_equal(counts[:, 1], ntx, err_msg="num_transmissions = number of transmissions")
        for col in ("surfaces", "materials", "vertices_x_m", "vertices_y_m", "vertices_z_m"):
            lengths = np.array([len(v) for v in p.column(col).to_pylist()])
            np.testing.assert_array_equal(lengths, counts[:, 2], err_msg=f"{col}: one entry per interaction")
    # the default radio traces diffraction to the receivers in a wall's shadow
    assert DIFFRACTION in seen_codes, sorted(seen_codes)


def test_doppler_is_the_rate_of_each_paths_delay(ds):
    """doppler_hz = v · k̂_aoa / λ where no wall slows the path; −f dτ/dt of a re-trace at the moved target
    (central difference) for every path of a few links, through walls included."""
    dt = 1e-4
    checked_walls = 0
    for e in ds.episodes[:3]:
        p, t, a = ds.table("paths", [e]), ds.table("truth", [e]), ds.table("anchors", [e])
        row = ds.table("episodes", [e]).to_pylist()[0]
        f_c = row["frequency_hz"]
        epoch, anchor, doppler, excess, aoa_t, aoa_p = _np(p, "epoch", "anchor_index", "doppler_hz",
                                                           "excess_delay_s", "aoa_theta_rad", "aoa_phi_rad")
        v = np.column_stack(_np(t, "vx_m_s", "vy_m_s") + [np.zeros(t.num_rows)])
        k_rx = np.column_stack([np.sin(aoa_t) * np.cos(aoa_p), np.sin(aoa_t) * np.sin(aoa_p), np.cos(aoa_t)])
        air = excess == 0
        expected = np.einsum("nj,nj->n", v[epoch], k_rx) * f_c / C
        np.testing.assert_allclose(doppler[air], expected[air], rtol=1e-9, atol=1e-9 * np.abs(expected).max())
        building = load_building(row["map"])
        tracer = Tracer(building, TraceConfig(max_order=CFG.radio.max_order, frequency_hz=f_c,
                                              transmission=CFG.radio.transmission))
        truth = np.column_stack(_np(t, "x_m", "y_m", "z_m"))
        anchors = np.column_stack(_np(a, "x_m", "y_m", "z_m"))
        surfaces, kinds = p.column("surfaces").to_pylist(), p.column("interactions").to_pylist()
        walls = np.flatnonzero(excess > 0)
        for k in np.unique(np.r_[walls[:1], walls[len(walls) // 2: len(walls) // 2 + 1], [0]]):
            link = (epoch == epoch[k]) & (anchor == anchor[k])
            pos = truth[epoch[k]][None]
            plus = tracer.trace(anchors[anchor[k]], pos + v[epoch[k]] * dt)
            minus = tracer.trace(anchors[anchor[k]], pos - v[epoch[k]] * dt)

            def delays(q):
                m = q.interaction != 0
                return {(tuple(q.surface[i][m[i]].tolist()), tuple(q.interaction[i][m[i]].tolist())): q.delay_s[i]
                        for i in range(len(q))}

            dp, dm = delays(plus), delays(minus)
            for i in np.flatnonzero(link):
                key = (tuple(surfaces[i]), tuple(kinds[i]))
                if key in dp and key in dm:
                    ref = -f_c * (dp[key] - dm[key]) / (2 * dt)
                    assert abs(doppler[i] - ref) <= 1e-6 * abs(ref) + 1e-6, (
                        f"episode {e} epoch {epoch[i]} anchor {anchor[i]}: doppler_hz {doppler[i]:.9g}, "
                        f"finite difference {ref:.9g}")
                    checked_walls += int(excess[i] > 0)
    assert checked_walls >= 3, f"only {checked_walls} through-wall rows checked"


def test_cir_is_the_band_limited_sum_of_the_paths(ds):
    e = ds.episodes[0]
    cir = ds.table("cir", [e]).to_pylist()
    p = ds.table("paths", [e])
    M = ds.table("anchors", [e]).num_rows
    f_c = ds.table("episodes", [e]).column("frequency_hz")[0].as_py()
    epoch, anchor, delay, re_, im_ = _np(p, "epoch", "anchor_index", "delay_s", "gain_re", "gain_im")
    link = epoch.astype(np.int64) * M + anchor
    B = CFG.radio.bandwidth_hz
    for row in cir[:: max(1, len(cir) // 25)]:
        sel = link == row["epoch"] * M + row["anchor_index"]
        h = np.asarray(row["h_re"]) + 1j * np.asarray(row["h_im"])
        if not sel.any():
            assert len(h) == 0 and np.isnan(row["start_s"])
            continue
        t = row["start_s"] + np.arange(len(h)) / row["sample_rate_hz"]
        a = (re_[sel] + 1j * im_[sel]) * np.exp(-2j * np.pi * f_c * delay[sel])  # taps, eq. (1) of channel.cir
        ref = (a[None, :] * pulse_shape(t[:, None] - delay[sel][None, :], B, "raised_cosine", CIR_ROLLOFF)).sum(1)
        err = np.abs(h - ref).max() / np.abs(ref).max()
        assert err < 2e-3, f"epoch {row['epoch']} anchor {row['anchor_id']}: CIR off the path sum by {err:.2e}"
        assert row["sample_rate_hz"] == 2 * B


def test_episode_content_depends_on_seed_and_index_only(ds, tmp_path):
    """The two episodes of a 2-episode dataset are the same rows as in the 6-episode one."""
    from dataclasses import replace

    small = load(run_dataset(replace(CFG, episodes=2), tmp_path / "small", workers=1).root)
    for table in ds.tables:
        for e in (0, 1):
            a, b = ds.table(table, [e]), small.table(table, [e])
            assert a.equals(b, check_metadata=True), f"{table} episode {e} depends on the number of episodes"
