"""Smoke tests of examples/: each runs at its --quick size and its recording is read back.

Every example runs as a subprocess in an empty working folder with ``--quick --save``;
it must exit 0, write nothing but the recording, and the recording must hold the
entities the example's docstring promises, with the right row counts, plus a few
physical checks on what was logged (image-source counts, mirror geometry, the Bayes
grid's peaks).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from raytrack.viz import component_rows, summarize_rrd

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_example(name: str, tmp_path: Path) -> tuple[Path, str, dict]:
    """Run ``examples/{name}.py --quick --save x.rrd`` inside ``tmp_path``; return the file, stdout, summary."""
    script = EXAMPLES / f"{name}.py"
    assert script.is_file(), f"missing example {script}"
    out = tmp_path / "x.rrd"
    proc = subprocess.run([sys.executable, str(script), "--quick", "--save", str(out)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, \
        f"{name} exited {proc.returncode}\n--- stdout\n{proc.stdout}\n--- stderr\n{proc.stderr}"
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written == ["x.rrd"], f"{name} wrote {written}; only the --save file is allowed"
    return out, proc.stdout, summarize_rrd(out)


def require(summary: dict, entities: list[str]) -> None:
    missing = [e for e in entities if e not in summary]
    assert not missing, f"entities {missing} not in the recording; it has {sorted(summary)}"


def printed_int(stdout: str, pattern: str) -> int:
    match = re.search(pattern, stdout)
    assert match, f"pattern {pattern!r} not found in the output:\n{stdout}"
    return int(match.group(1))


def check_epochs(summary: dict, entities: list[str], epochs: int) -> None:
    """Each entity has one temporal row per epoch on the step timeline, steps 0..epochs-1."""
    for e in entities:
        info = summary[e]
        assert info["temporal_rows"] == epochs, f"{e}: {info['temporal_rows']} rows on the timeline, {epochs} epochs"
        assert "step" in info["timelines"] and "time" in info["timelines"], f"{e}: timelines {info['timelines']}"
        assert info["ranges"]["step"] == [0, epochs - 1], f"{e}: step range {info['ranges']['step']}"


def test_free_space_vs_multipath(tmp_path):
    out, stdout, s = run_example("01_free_space_vs_multipath", tmp_path)
    require(s, ["world/building/concrete", "world/anchors", "world/receivers", "world/paths/TX",
                "plots/power_db/rx_0", "plots/delay_spread_ns/rx_0"])
    num_rx = s["world/receivers"]["instances"]
    cirs = [e for e in s if e.startswith("plots/cir/")]
    assert len(cirs) == 2, f"expected the band-limited CIR and the taps of one receiver, got {cirs}"
    for e in ["world/paths/TX", *cirs]:
        assert s[e]["temporal_rows"] == 4 and s[e]["ranges"]["max_order"] == [0, 3], f"{e}: {s[e]}"
    # A rectangular room has 4n^2 + 2 images of exactly n >= 1 reflections, all visible:
    # 1, 7, 25, 63 paths per receiver up to orders 0..3.
    strips = component_rows(out, "world/paths/TX", "LineStrips3D:strips")
    counts = [len(row) for row in strips]
    assert counts == [num_rx * n for n in (1, 7, 25, 63)], f"paths per order {counts} for {num_rx} receivers"
    for k, row in enumerate(strips):
        vertices = sorted({len(strip) for strip in row})
        assert vertices == list(range(2, k + 3)), f"order {k}: polylines with {vertices} vertices"


def test_virtual_sources(tmp_path):
    out, stdout, s = run_example("02_virtual_sources", tmp_path)
    require(s, ["world/building/concrete", "world/tx", "world/image", "world/mirror_axis", "world/receivers",
                "world/paths/TX", "world/virtual_rays", "world/reflection_points"])
    tx = component_rows(out, "world/tx", "Points3D:positions")[0][0]
    image = component_rows(out, "world/image", "Points3D:positions")[0][0]
    np.testing.assert_allclose(image, [tx[0], -tx[1], tx[2]], atol=1e-6, err_msg="image is not the mirror across y = 0")
    points = component_rows(out, "world/reflection_points", "Points3D:positions")[0]
    rays = component_rows(out, "world/virtual_rays", "LineStrips3D:strips")[0]
    assert len(points) == len(rays) > 0, f"{len(points)} reflection points, {len(rays)} virtual rays"
    np.testing.assert_allclose(points[:, 1], 0.0, atol=1e-6, err_msg="reflection points off the wall plane")
    # Each reflected path TX -> P -> RX is as long as the straight line image -> RX (float32 in the file).
    reflected = [p for p in component_rows(out, "world/paths/TX", "LineStrips3D:strips")[0] if len(p) == 3]
    assert len(reflected) == len(points), f"{len(reflected)} reflected polylines, {len(points)} reflection points"
    for p in reflected:
        length = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        np.testing.assert_allclose(length, np.linalg.norm(p[-1] - image), rtol=1e-5,
                                   err_msg=f"path {p.tolist()}: length vs |RX - image|")
    receivers = s["world/receivers"]["instances"]
    agree = printed_int(stdout, r"hand-made specular test for (\d+) of")
    assert agree == receivers, f"tracer and the specular-point test agree on {agree} of {receivers} receivers"


def test_office_paths(tmp_path):
    out, stdout, s = run_example("03_office_paths", tmp_path)
    require(s, ["world/building/concrete", "world/building/plasterboard", "world/anchors", "world/receivers",
                "world/paths/A1", "floorplan/walls", "floorplan/free_space", "plots/cir/rx_0"])
    assert s["world/anchors"]["instances"] == 6, f"office anchors: {s['world/anchors']['instances']}"
    rows = [line for line in stdout.splitlines() if re.match(r"^\S.*\s+-?\d+\s+(yes|no)\s", line)]
    assert len(rows) == s["world/receivers"]["instances"], f"table rows {rows} vs receivers"
    traced = printed_int(stdout, r"order \d, (\d+) paths")
    # A path through walls is drawn dashed (several strips), every other path as one strip.
    assert s["world/paths/A1"]["instances"] >= traced, f"{s['world/paths/A1']['instances']} strips, {traced} paths"


def test_bayes_grid(tmp_path):
    out, stdout, s = run_example("04_bayes_grid", tmp_path)
    fields = ["prior", "likelihood_naive", "posterior_naive", "likelihood_map", "posterior_map"]
    require(s, [f"bayes/{f}/{layer}" for f in fields for layer in ("field", "walls", "markers")]
            + ["world/building/concrete", "world/anchors", "world/truth", "world/paths/A3"])
    nx, ny = printed_int(stdout, r"grid (\d+) x"), printed_int(stdout, r"grid \d+ x (\d+)")
    markers = component_rows(out, "bayes/prior/markers", "Points2D:positions")[0]  # pixels: truth, predicted, ghost
    peaks = {}
    for f in fields:
        buffer = component_rows(out, f"bayes/{f}/field", "DepthImage:buffer")[0]
        image = np.frombuffer(np.asarray(buffer, dtype=np.uint8).tobytes(), dtype=np.float32)
        assert image.size == nx * ny, f"{f}: {image.size} pixels for a {nx} x {ny} grid"
        row, col = np.unravel_index(np.argmax(image.reshape(ny, nx)), (ny, nx))
        peaks[f] = np.array([col + 0.5, row + 0.5])
    cell_m = float(re.search(r"grid \d+ x \d+ at ([\d.]+) m", stdout).group(1))
    np.testing.assert_allclose(peaks["prior"], markers[1], atol=1.0, err_msg="prior peak vs the predicted position")
    np.testing.assert_allclose(peaks["posterior_naive"], markers[2], atol=1e-3, err_msg="naive peak vs ghost marker")
    ghost_m = cell_m * np.linalg.norm(markers[2] - markers[0])
    map_m = cell_m * np.linalg.norm(peaks["posterior_map"] - markers[0])
    assert ghost_m > 0.5, f"the naive posterior peaks {ghost_m:.2f} m from the truth: no ghost to remove"
    assert map_m < 0.5, f"the map-aware posterior peaks {map_m:.2f} m from the truth"


def test_ml_vs_physics_mall(tmp_path):
    out, stdout, s = run_example("05_ml_vs_physics_mall", tmp_path)
    epochs = printed_int(stdout, r"mall: (\d+) epochs")
    particles = printed_int(stdout, r"(\d+) particles")
    require(s, ["world/building/glass", "world/anchors", "world/fingerprints", "floorplan/walls"])
    check_epochs(s, ["world/truth", "world/estimates/knn", "world/estimates/pf", "world/estimates/pf/ellipse",
                     "world/estimates/knn/trail", "world/particles/pf", "plots/error/knn", "plots/error/pf",
                     "plots/ess/pf"], epochs)
    p = s["world/particles/pf"]
    assert p["min_instances"] == p["max_instances"] == particles, f"particles per epoch {p}, expected {particles}"
    assert s["world/fingerprints"]["instances"] == printed_int(stdout, r"training set: (\d+) traced points")
    table = {m.group(1): m for m in re.finditer(r"^(knn|pf)\s+([\d.]+)\s", stdout, flags=re.M)}
    assert sorted(table) == ["knn", "pf"], f"metrics rows {sorted(table)}"


def test_kalman_vs_particle(tmp_path):
    out, stdout, s = run_example("06_kalman_vs_particle", tmp_path)
    epochs = printed_int(stdout, r"office: (\d+) epochs")
    particles = printed_int(stdout, r"(\d+) particles")
    require(s, ["world/building/concrete", "world/anchors", "floorplan/walls"])
    check_epochs(s, [f"{root}/{e}" for root in ("world/estimates", "floorplan/estimates")
                     for e in ("ekf", "ekf/ellipse", "pf", "pf/ellipse")]
                 + ["world/truth", "world/particles/pf", "plots/error/ekf", "plots/error/pf", "plots/ess/pf"], epochs)
    for root in ("world/estimates", "floorplan/estimates"):  # one segment per epoch after the first
        for name in ("ekf", "pf"):
            trail = s[f"{root}/{name}/trail"]
            assert trail["temporal_rows"] == epochs - 1 and trail["ranges"]["step"] == [1, epochs - 1], trail
    p = s["world/particles/pf"]
    assert p["min_instances"] == p["max_instances"] == particles, f"particles per epoch {p}, expected {particles}"
    assert re.search(r"^pf\s+\d", stdout, flags=re.M) and re.search(r"^ekf\s+\d", stdout, flags=re.M), stdout


@pytest.mark.parametrize("script", sorted(p.name for p in EXAMPLES.glob("[0-9][0-9]_*.py")))
def test_every_example_is_tested(script):
    tested = {name.removeprefix("test_") for name in globals() if name.startswith("test_")}
    topic = script[3:-3]
    assert topic in tested, f"examples/{script} has no smoke test (expected test_{topic})"
