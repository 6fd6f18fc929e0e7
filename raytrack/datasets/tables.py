"""An :class:`~raytrack.datasets.episode.Episode` as Arrow tables, in the fixed row order.

Ragged per-path data (one entry per interaction) becomes Arrow list columns built from
offsets and flat values, never a Python loop over paths. String columns become Arrow
dictionaries; ``anchor_id``'s is the map's anchor list, so every episode of a map
carries the same one.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from raytrack.channel.cir import band_limited_cir
from raytrack.channel.doppler import Slabs, doppler_hz
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.datasets.config import DatasetConfig
from raytrack.datasets.episode import Episode
from raytrack.datasets.schema import COLUMNS, LABEL, schema
from raytrack.tracing.paths import NONE, Paths

CIR_PULSE = "raised_cosine"
CIR_ROLLOFF = 0.5
"""The receiver's pulse (:func:`raytrack.channel.toa.measure_toa`'s default), so the
stored CIR is the noise-free version of what the TOA detector saw."""


def episode_tables(cfg: DatasetConfig, ep: Episode, map_sha256: str, building) -> dict[str, pa.Table]:
    """Every table of one episode (``cir`` only with ``cfg.with_cir``).

    Parameters
    ----------
    cfg : DatasetConfig
    ep : Episode
    map_sha256 : str
        Digest of the map's files (``dataset.json``).
    building : Building
        The map (for material names).
    """
    meas = ep.measurements
    T, M = meas.toa_s.shape
    epoch = np.repeat(np.arange(T, dtype=np.int32), M)  # (epoch, anchor) rows, epoch-major
    anchor = np.tile(np.arange(M, dtype=np.int32), T)
    ids = _anchor_ids(meas.anchor_ids, building)
    paths = _paths_columns(meas.paths, ids, building, ep.truth.velocity_m_s)
    link = paths.pop("_link")
    out = {
        "anchors": _table("anchors", {
            "episode": np.full(M, ep.index, np.int32), "anchor_index": np.arange(M, dtype=np.int32),
            "anchor_id": ids, "x_m": meas.anchors_m[:, 0], "y_m": meas.anchors_m[:, 1],
            "z_m": meas.anchors_m[:, 2],
        }),
        "truth": _truth(ep),
        "measurements": _table("measurements", {
            "episode": np.full(T * M, ep.index, np.int32), "epoch": epoch, "time_s": meas.time_s[epoch],
            "anchor_index": anchor, "anchor_id": ids.take(anchor),
            "toa_s": meas.toa_s.ravel(), "rss_dbm": meas.rss_dbm.ravel(),
            "detected": np.isfinite(meas.toa_s).ravel(), "los": meas.los.ravel(),
            "distance_m": meas.distance_m.ravel(), "first_path_excess_delay_s": meas.first_path_excess_delay_s.ravel(),
            "nlos_bias_s": (meas.toa_s - meas.distance_m / SPEED_OF_LIGHT_M_S).ravel(),
            "walls_crossed": meas.walls_crossed.ravel().astype(np.int32),
            "snr_db": np.where(np.isfinite(meas.toa_s), meas.snr_db, np.nan).ravel(),
            "num_paths": np.bincount(link, minlength=T * M).astype(np.int32),
        }),
    }
    n_paths = len(paths["path"])
    out["paths"] = _table("paths", {"episode": np.full(n_paths, ep.index, np.int32), **paths})
    if cfg.with_cir:
        out["cir"] = _cir(ep, cfg.radio.bandwidth_hz, ids)
    out["episodes"] = _episode_row(cfg, ep, map_sha256, n_paths)
    return out


def _table(name: str, columns: dict) -> pa.Table:
    sch = schema(name)
    arrays = [_array(columns[c.name], c.type) for c in COLUMNS[name]]
    return pa.Table.from_arrays(arrays, schema=sch)


def _array(values, type_: pa.DataType) -> pa.Array:
    if isinstance(values, pa.Array):
        return values if values.type == type_ else values.cast(type_)
    if type_ == LABEL:  # a label of the episode: a dictionary of the values met, in order
        return pa.array(values, pa.string()).dictionary_encode()
    # from_pandas: a NaN in a float column is a missing value, written as an Arrow null (DuckDB's
    # avg() and polars' mean() skip nulls; a NaN would poison them)
    return pa.array(values, type=type_, from_pandas=pa.types.is_floating(type_))


def _anchor_ids(ids: tuple, building) -> pa.DictionaryArray:
    """The episode's anchor ids, coded against the map's anchor list (sidecar order)."""
    names = [a.id for a in building.anchors]
    where = {name: k for k, name in enumerate(names)}
    return pa.DictionaryArray.from_arrays(pa.array([where[i] for i in ids], pa.int32()), pa.array(names, pa.string()))


def _truth(ep: Episode) -> pa.Table:
    tr = ep.truth
    T = len(tr)
    return _table("truth", {
        "episode": np.full(T, ep.index, np.int32), "epoch": np.arange(T, dtype=np.int32), "time_s": tr.time_s,
        "x_m": tr.position_m[:, 0], "y_m": tr.position_m[:, 1], "z_m": tr.position_m[:, 2],
        "vx_m_s": tr.velocity_m_s[:, 0], "vy_m_s": tr.velocity_m_s[:, 1],
        "speed_m_s": np.hypot(tr.velocity_m_s[:, 0], tr.velocity_m_s[:, 1]), "room": ep.room.astype(np.int32),
    })


def _episode_row(cfg: DatasetConfig, ep: Episode, map_sha256: str, n_paths: int) -> pa.Table:
    meas = ep.measurements
    freq = float(meas.paths[0].frequency_hz) if meas.paths else float("nan")
    return _table("episodes", {
        "episode": [ep.index], "map": [ep.map_name], "map_sha256": [map_sha256], "trajectory": [ep.trajectory],
        "reversed": [ep.reversed], "start_waypoint": [ep.start_waypoint], "speed_m_s": [ep.speed_m_s],
        "num_epochs": [len(ep.truth)], "num_anchors": [len(ep.anchors)], "rate_hz": [cfg.rate_hz],
        "height_m": [float(ep.truth.position_m[0, 2])], "frequency_hz": [freq],
        "bandwidth_hz": [cfg.radio.bandwidth_hz], "max_order": [cfg.radio.max_order],
        "v_max_m_s": [cfg.v_max_m_s], "a_max_m_s2": [cfg.a_max_m_s2],
        "max_speed_m_s": [ep.truth.max_speed_m_s()], "max_acceleration_m_s2": [ep.truth.max_acceleration_m_s2()],
        "los_fraction": [float(meas.los.mean())], "detected_fraction": [float(np.isfinite(meas.toa_s).mean())],
        "num_paths": [n_paths], "seed": [cfg.seed], "seed_spawn_key": [ep.index],
    })


def _ragged(values: np.ndarray, mask: np.ndarray, type_: pa.DataType) -> pa.ListArray:
    """``(N, W)`` padded per-interaction values → a list column of the unpadded ones."""
    offsets = np.concatenate([[0], np.cumsum(mask.sum(axis=1))]).astype(np.int32)
    return pa.ListArray.from_arrays(pa.array(offsets, pa.int32()), pa.array(values[mask], type=type_))


def _paths_columns(per_anchor: tuple, anchor_ids: pa.DictionaryArray, building, velocity_m_s: np.ndarray) -> dict:
    """All anchors' paths, concatenated and ordered by (epoch, anchor, delay).

    ``velocity_m_s`` ``(T, 3)`` is the target's truth velocity per epoch (the receivers of
    every anchor's trace); the anchors are static.

    Returns the paths table's columns (but ``episode``) and ``_link`` (epoch × M +
    anchor of each row) for the per-link path counts.
    """
    width = max([p.width for p in per_anchor] + [1])
    slabs = {f: Slabs.of_building(building, f) for f in {p.frequency_hz for p in per_anchor}}
    parts = [_flat(p, m, width, doppler_hz(p, np.zeros(3), velocity_m_s, slabs=slabs[p.frequency_hz]))
             for m, p in enumerate(per_anchor)]
    cat = {k: np.concatenate([part[k] for part in parts]) for k in parts[0]}
    order = np.lexsort((cat["delay_s"], cat["anchor_index"], cat["epoch"]))  # stable: ties keep trace order
    cat = {k: v[order] for k, v in cat.items()}
    link = cat["epoch"] * len(per_anchor) + cat["anchor_index"]
    first = np.searchsorted(link, link, side="left")  # first row of each (epoch, anchor) group
    mask = cat["interaction"] != NONE
    materials = np.array([m.name for m in building.materials] + [""], dtype=object)  # index -1: padding
    gain = cat["gain"]
    with np.errstate(divide="ignore"):
        power_db = 10.0 * np.log10(np.abs(gain) ** 2)
    return {
        "_link": link,
        "epoch": cat["epoch"].astype(np.int32), "anchor_index": cat["anchor_index"].astype(np.int32),
        "anchor_id": anchor_ids.take(pa.array(cat["anchor_index"])),
        "path": (np.arange(len(link)) - first).astype(np.int32),
        "delay_s": cat["delay_s"], "excess_delay_s": cat["excess_delay_s"], "length_m": cat["length_m"],
        "doppler_hz": cat["doppler_hz"], "gain_re": gain.real, "gain_im": gain.imag, "power_db": power_db,
        "order": cat["order"].astype(np.int32), "num_transmissions": cat["num_transmissions"].astype(np.int32),
        "los": cat["los"], "aod_theta_rad": cat["aod_theta_rad"], "aod_phi_rad": cat["aod_phi_rad"],
        "aoa_theta_rad": cat["aoa_theta_rad"], "aoa_phi_rad": cat["aoa_phi_rad"],
        "interactions": _ragged(cat["interaction"].astype(np.int8), mask, pa.int8()),
        "surfaces": _ragged(cat["surface"].astype(np.int32), mask, pa.int32()),
        "materials": _ragged(materials[cat["material"]], mask, pa.string()),
        "vertices_x_m": _ragged(cat["vertices_m"][..., 0], mask, pa.float64()),
        "vertices_y_m": _ragged(cat["vertices_m"][..., 1], mask, pa.float64()),
        "vertices_z_m": _ragged(cat["vertices_m"][..., 2], mask, pa.float64()),
    }


def _flat(p: Paths, anchor_index: int, width: int, doppler: np.ndarray) -> dict:
    """One anchor's paths (and their Doppler shifts) as flat arrays, per-interaction columns padded to ``width``."""
    n, pad = len(p), width - p.width

    def widen(a: np.ndarray, fill) -> np.ndarray:
        if pad == 0:
            return a
        return np.concatenate([a, np.full((n, pad) + a.shape[2:], fill, dtype=a.dtype)], axis=1)

    return {
        "epoch": p.rx_index.astype(np.int64), "anchor_index": np.full(n, anchor_index, np.int64),
        "delay_s": p.delay_s, "excess_delay_s": p.excess_delay_s, "length_m": p.length_m, "doppler_hz": doppler,
        "gain": p.gain,
        "order": p.order, "num_transmissions": p.num_transmissions, "los": p.los,
        "aod_theta_rad": p.aod_theta_rad, "aod_phi_rad": p.aod_phi_rad,
        "aoa_theta_rad": p.aoa_theta_rad, "aoa_phi_rad": p.aoa_phi_rad,
        "interaction": widen(p.interaction, NONE), "surface": widen(p.surface, -1),
        "material": widen(p.material, -1), "vertices_m": widen(p.vertices_m, np.nan),
    }


def _cir(ep: Episode, bandwidth_hz: float, anchor_ids: pa.DictionaryArray) -> pa.Table:
    """Noise-free band-limited CIR per (epoch, anchor), trimmed to its non-zero samples."""
    meas = ep.measurements
    T, M = meas.toa_s.shape
    starts, rates, re, im, lengths = [], [], [], [], []
    for m, p in enumerate(meas.paths):  # one grid per anchor; M is small
        cir = band_limited_cir(p, bandwidth_hz=bandwidth_hz, pulse=CIR_PULSE, rolloff=CIR_ROLLOFF, num_rx=T)
        nz = cir.h != 0
        any_nz = nz.any(axis=1)
        lo = np.where(any_nz, np.argmax(nz, axis=1), 0)
        hi = np.where(any_nz, nz.shape[1] - np.argmax(nz[:, ::-1], axis=1), 0)  # one past the last non-zero
        k = np.arange(nz.shape[1])
        keep = (k >= lo[:, None]) & (k < hi[:, None])
        starts.append(np.where(any_nz, cir.time_s[lo], np.nan))
        rates.append(np.full(T, cir.sample_rate_hz))
        re.append(cir.h.real[keep].astype(np.float32))
        im.append(cir.h.imag[keep].astype(np.float32))
        lengths.append(hi - lo)
    # reorder from anchor-major to the table's (epoch, anchor) order
    L = np.stack(lengths, axis=1)  # (T, M)
    offsets_am = np.concatenate([[0], np.cumsum(np.stack(lengths).ravel())])  # anchor-major row starts
    rows_am = (np.arange(M)[None, :] * T + np.arange(T)[:, None]).ravel()  # epoch-major → anchor-major row
    offsets = np.concatenate([[0], np.cumsum(L.ravel())]).astype(np.int64)
    # flat index of every output sample: its row's source start plus its place in the row
    take = np.repeat(offsets_am[rows_am] - offsets[:-1], L.ravel()) + np.arange(offsets[-1])
    flat_re, flat_im = np.concatenate(re)[take], np.concatenate(im)[take]
    offsets = offsets.astype(np.int32)
    epoch = np.repeat(np.arange(T, dtype=np.int32), M)
    anchor = np.tile(np.arange(M, dtype=np.int32), T)
    return _table("cir", {
        "episode": np.full(T * M, ep.index, np.int32), "epoch": epoch, "anchor_index": anchor,
        "anchor_id": anchor_ids.take(anchor),
        "start_s": np.stack(starts, axis=1).ravel(), "sample_rate_hz": np.stack(rates, axis=1).ravel(),
        "h_re": pa.ListArray.from_arrays(pa.array(offsets), pa.array(flat_re, pa.float32())),
        "h_im": pa.ListArray.from_arrays(pa.array(offsets), pa.array(flat_im, pa.float32())),
    })
