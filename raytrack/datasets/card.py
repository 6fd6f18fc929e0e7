"""The dataset card: ``README.md`` in the dataset folder, generated from the schema.

It opens with YAML front matter in the Hugging Face datasets style
(:func:`front_matter`: licence, one ``config`` per table with its ``data_files`` per
split), so the Hub and ``datasets.load_dataset(DIR, TABLE)`` find the tables and never
merge two tables of different schemas. Then it says how the data were made
(configuration, maps and their digests, versions), how to read them without raytrack,
and what every column means, with its unit.
"""

from __future__ import annotations

import json

from raytrack.channel.toa import causality_margin_s
from raytrack.datasets.layout import HELD_OUT_DIVISOR, SPLITS
from raytrack.datasets.legacy import OLD_TRANSMISSION
from raytrack.datasets.schema import COLUMNS, SCHEMA_VERSION
from raytrack.datasets.tables import CIR_PULSE, CIR_ROLLOFF
from raytrack.em.interactions import InteractionType as K

DEFAULT_CONFIG = "measurements"
"""The table a viewer opens first."""

_TABLE_DOC = {
    "episodes": "one row per episode: map, how the truth was drawn, radio settings, summary and seed",
    "anchors": "one row per anchor of the episode",
    "truth": "one row per epoch: the target's true position and velocity",
    "measurements": "one row per (epoch, anchor): what the receiver reports, and the ground-truth labels",
    "paths": "one row per traced propagation path of each (epoch, anchor), by increasing delay",
    "cir": "one row per (epoch, anchor): the noise-free band-limited channel impulse response",
}


def _code(kind: K) -> str:
    return f"{int(kind)} `{kind.name}`"


def _traced_here(radio: dict) -> str:
    """Which of the optional kinds this dataset's radio traced (keys absent in older manifests: off)."""
    on = [name for name in ("diffraction", "scattering") if radio.get(name, False)]
    if not on:
        return "this dataset traced neither."
    what = " and ".join(on)
    if radio.get("diffraction") == "shadow":
        what = what.replace("diffraction", "diffraction (to the receivers in a wall's shadow, 10 dB or more "
                                           "off the direct path)", 1)
    if radio.get("scattering", False):
        s = radio.get("scattering_coefficient")
        what += (f" (tiles of {radio.get('scattering_tile_m', 0.5):g} m, "
                 + ("each material's own scattering coefficient)" if s is None else f"S = {s:g} for every material)"))
    return f"this dataset traced {what}."


def _yaml_str(text: str) -> str:
    """A YAML scalar in double quotes (JSON's string syntax is YAML's)."""
    return json.dumps(text, ensure_ascii=False)


def front_matter(manifest: dict) -> list[str]:
    """The card's YAML front matter, ``---`` lines included: licence, tags, one config per table.

    A config lists, per split with episodes, the glob of that table's shards of the split
    (``measurements/train-*.parquet``).
    """
    cfg = manifest["config"]
    names = ", ".join(m["name"] for m in manifest["maps"])
    splits = [s for s in SPLITS if any(sh["split"] == s for sh in manifest["shards"])]
    lines = ["---", f"license: {cfg['license']}", f"pretty_name: {_yaml_str('raytrack simulated RF tracking: ' + names)}",
             "tags:", "- raytrack", "- indoor-positioning", "- rf-tracking", "- ray-tracing", "- simulation",
             "configs:"]
    for table in manifest["tables"]:
        lines.append(f"- config_name: {table}")
        if table == DEFAULT_CONFIG:
            lines.append("  default: true")
        lines.append("  data_files:")
        for split in splits:
            lines += [f"  - split: {split}", f"    path: {_yaml_str(f'{table}/{split}-*.parquet')}"]
    return lines + ["---", ""]


def dataset_card(manifest: dict) -> str:
    """Markdown text of the card for ``manifest`` (deterministic: no dates)."""
    cfg = manifest["config"]
    radio = cfg["radio"]
    tables = manifest["tables"]
    counts = {s: sum(sh["num_episodes"] for sh in manifest["shards"] if sh["split"] == s) for s in SPLITS}
    ranges, first = [], 0
    for s in SPLITS:
        if counts[s]:
            ranges.append(f"`{s}` episodes {first}–{first + counts[s] - 1} ({counts[s]})")
        first += counts[s]
    lines = front_matter(manifest) + [
        "# raytrack simulated RF tracking dataset",
        "",
        f"{cfg['episodes']} episodes of a target walking through "
        f"{', '.join(m['name'] for m in manifest['maps'])}, {cfg['seconds']:g} s at {cfg['rate_hz']:g} Hz each, "
        "measured by fixed anchors. Every specular path between each anchor and the target was traced through the "
        "building mesh (exact image-source method, up to "
        f"{radio['max_order']} reflections, direct paths through walls); the time of arrival is the first path a "
        f"receiver of {radio['bandwidth_hz'] / 1e6:g} MHz detects on the noisy band-limited CIR, so NLOS bias "
        "comes from the physics.",
        "",
        f"Made by raytrack {manifest['raytrack_version']} (schema version {SCHEMA_VERSION}, pyarrow "
        f"{manifest['pyarrow_version']}). `dataset.json` holds the full configuration, a SHA-256 digest of every "
        "map file, the surfaces of each map (to decode `surfaces`) and every episode's seed.",
        "",
        "## Reading it (no raytrack needed)",
        "",
        "One folder per table, each a set of Parquet shards `TABLE/SPLIT-KKKKK-of-NNNNN.parquet` of consecutive "
        f"episodes (at most {cfg['episodes_per_shard']} per shard); row group k of a shard is its k-th episode, "
        "and every table has the `episode` column. Splits, by episode number: " + "; ".join(ranges) + " (the last "
        f"2 × ⌊N/{HELD_OUT_DIVISOR}⌋ episodes are held out; `dataset.json` lists each episode's split and every "
        "shard). The tables have different schemas: read one table at a time (one Hugging Face config each).",
        "",
        "```python",
        "import pandas as pd                      # or pyarrow.parquet.read_table(\"DIR/measurements\")",
        "meas = pd.read_parquet(\"DIR/measurements\")",
        "paths = pd.read_parquet(\"DIR/paths\", filters=[(\"episode\", \"==\", 0)])",
        "",
        "import polars as pl",
        "truth = pl.read_parquet(\"DIR/truth/train-*.parquet\")",
        "",
        "import duckdb",
        "duckdb.sql(\"SELECT episode, avg(nlos_bias_s) FROM 'DIR/measurements/*.parquet' "
        "WHERE detected AND NOT los GROUP BY episode\")",
        "",
        "import datasets                          # Hugging Face: one config per table",
        "train = datasets.load_dataset(\"DIR\", \"measurements\", split=\"train\")",
        "```",
        "",
        "A shard is complete when its `episodes` file exists (it is moved into place last). With raytrack: "
        "`raytrack.datasets.load(DIR)` (`.split(\"test\")` lists that split's episodes), and "
        "`raytrack.datasets.export_episode_csv(DIR, episode, OUT)` writes the `ANCHORS.csv`/`MEAS.csv` that "
        "`raytrack track` reads.",
        "",
        "## Conventions",
        "",
        "* SI units throughout (the unit of each column is below and in each Parquet field's metadata, keys "
        "`unit` and `description`); `-` marks identifiers, labels, counts and flags; `1` a dimensionless amplitude.",
        "* Missing values (no detection, no path) are Arrow nulls (SQL NULL: `avg()` skips them); padding "
        "inside list columns (unused vertex slots) stays NaN. Schema version 1 datasets wrote NaN for both.",
        "* Identifiers and labels (`anchor_id`, `map`, `map_sha256`, `trajectory`) are Arrow dictionaries "
        "(pandas: categorical; DuckDB: VARCHAR); `anchor_id`'s dictionary is the map's anchor list. `materials` is a "
        "list of strings, dictionary-encoded in the Parquet pages.",
        f"* `interactions` holds NVIDIA Sionna RT's `InteractionType` codes: {_code(K.SPECULAR)} (a reflection), "
        f"{_code(K.REFRACTION)} (a transmission through a wall), {_code(K.DIFFRACTION)} (an edge diffraction, "
        f"traced when the radio's `diffraction` is on) and {_code(K.DIFFUSE)} (a diffuse scattering off a rough "
        f"wall's tile, traced when the radio's `scattering` is on); {_traced_here(radio)} "
        f"Schema versions 1 and 2 wrote {OLD_TRANSMISSION} for a transmission "
        f"(`raytrack.datasets.load` reads it as {int(K.REFRACTION)}).",
        "* Positions are in the map's world frame, z up. Angles: zenith θ from +z, azimuth φ from +x towards +y.",
        "* TOA is the one-way flight time from anchor to target. A detector may fire up to one pulse period "
        f"({causality_margin_s(radio['bandwidth_hz']) * 1e9:.2f} ns here) before distance/c.",
        "* Path gains follow NVIDIA Sionna RT's `a`: λ/(4πL) × the interactions' Jones matrices × antenna "
        "patterns (isotropic, vertical polarisation), without the propagation phase exp(−j2πfτ).",
        "* Reciprocity: each anchor is traced as the transmitter; `aod_*` angles are at the anchor, `aoa_*` at "
        "the target.",
        "* Doppler (`paths.doppler_hz`): the shift at the carrier for the target's truth velocity of the epoch "
        "(`truth.vx_m_s`, `vy_m_s`; anchors static), −f dτ/dt of the path's `delay_s`: v · k̂ / λ with k̂ the "
        "unit direction the path arrives from at the target (from `aoa_*`), plus the rate at which a "
        "penetrated wall's excess delay changes with the angle. Positive when the path shortens (NVIDIA Sionna "
        "RT's sign); a channel at time t after the epoch is a · exp(j2π f_D t). Null in datasets of schema "
        "version 3 or older.",
        f"* CIR: {CIR_PULSE.replace('_', ' ')} pulse of roll-off {CIR_ROLLOFF} (the receiver's), "
        f"p(0) = 1, sampled at twice the bandwidth, noise-free, float32, trimmed to its non-zero samples."
        if "cir" in tables else "* No CIR table (generate with `--with-cir`).",
        "* Randomness: episode i draws everything from `numpy.random.SeedSequence(seed, spawn_key=(i,))`, so "
        "the tables do not depend on the number of workers; episode i uses map `maps[i % len(maps)]`.",
        "* Integrity: every Parquet page carries a CRC-32 "
        "(`pyarrow.parquet.ParquetFile(path, page_checksum_verification=True)` checks it).",
        "",
        "## Tables",
        "",
    ]
    for table in tables:
        lines += [f"### `{table}`", "", _TABLE_DOC[table] + ".", "", "| column | type | unit | meaning |",
                  "|---|---|---|---|"]
        lines += [f"| `{c.name}` | {c.type} | {c.unit} | {c.description.replace('|', '/')} |" for c in COLUMNS[table]]
        lines.append("")
    lines += ["## Maps", ""]
    for m in manifest["maps"]:
        lines.append(f"* `{m['name']}` (`{m['map']}`): sha256 `{m['sha256']}`, {len(m['anchors'])} anchors, "
                     f"{len(m['surfaces'])} surfaces, carrier {m['frequency_hz'] / 1e9:g} GHz, tracking height "
                     f"{m['tracking_height_m']:g} m")
    lines += ["", "## Configuration", "", "```json", json.dumps(cfg, indent=1), "```", ""]
    return "\n".join(lines)
