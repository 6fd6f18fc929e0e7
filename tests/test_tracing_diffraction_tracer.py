"""Edge diffraction as a stage of the tracer: ``TraceConfig(diffraction=True)``.

Oracles: the stage's paths are exactly :func:`trace_diffraction`'s and, with reflections
allowed, :mod:`~raytrack.tracing.edge_reflection`'s, joined to the specular trace by
:func:`concatenate`; the result's width is the specular trace's; the wedges are extracted
once per tracer, however many calls.
"""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.em.interactions import DIFFRACTION, INTERACTION_NAMES
from raytrack.errors import InputError
from raytrack.io import load_building
from raytrack.tracing import Tracer, TraceConfig, trace
from raytrack.tracing import wedges as wedges_module
from raytrack.tracing.diffraction import trace_diffraction
from raytrack.tracing.edge_reflection import edge_reflection_paths, find_edge_reflections
from raytrack.tracing.wedges import wedges_of
from raytrack.tracing.paths import concatenate

# Around the corner of the L corridor (the corner's convex wedge at x = 17.5, y = 2.5):
# the first receiver sees A1 directly, the others only by reflections and the edge.
TX_M = np.array([1.0, 1.25, 2.5])
RX_M = np.array([[15.0, 1.5, 1.2], [18.75, 5.0, 1.2], [18.75, 9.0, 1.2], [18.0, 13.0, 1.2]])


@pytest.fixture(scope="module")
def lcorridor():
    return load_building("lcorridor")


def test_diffraction_off_by_default_and_on_adds_exactly_the_diffracted_paths(lcorridor):
    tracer = Tracer(lcorridor, TraceConfig(max_order=2))
    specular = tracer.trace(TX_M, RX_M)
    assert not np.any(specular.interaction == DIFFRACTION), "diffraction traced with the default config"
    both = tracer.trace(TX_M, RX_M, diffraction=True)
    w = wedges_of(tracer.scene)
    combos = edge_reflection_paths(tracer.scene, w, find_edge_reflections(tracer.scene, w, TX_M, RX_M), TX_M, RX_M,
                                   lcorridor.frequency_hz, tracer.config)
    first_order = trace_diffraction(tracer.scene, TX_M, RX_M)
    assert len(combos) > 0 and len(first_order) > 0
    expected = concatenate([specular, first_order, combos])
    assert len(both) == len(specular) + len(first_order) + len(combos)
    assert both.width == specular.width == TraceConfig(max_order=2).width  # the width does not follow the flag
    for name in expected.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(both, name), getattr(expected, name), err_msg=name)
    # Without reflections only the first-order diffracted paths are added.
    direct = tracer.trace(TX_M, RX_M, max_order=0, diffraction=True)
    assert len(direct) == len(tracer.trace(TX_M, RX_M, max_order=0)) + len(first_order)
    # Behind the corner (receivers 1-3) the diffracted path is shorter than any reflection.
    for r in (1, 2, 3):
        mine = both.rx_index == r
        first = int(np.argmin(np.where(mine, both.delay_s, np.inf)))
        assert both.interaction[first, 0] == DIFFRACTION, f"rx {r}: first arrival {both.interaction[first]}"


def test_the_convenience_call_takes_the_switch(lcorridor):
    p = trace(lcorridor, TX_M, RX_M[1:2], max_order=1, diffraction=True)
    assert np.any(p.interaction == DIFFRACTION)
    assert INTERACTION_NAMES[DIFFRACTION] == "diffraction"


def test_wedges_are_extracted_once_per_tracer(lcorridor, monkeypatch):
    calls = []
    real = wedges_module.extract_wedges

    def counting(scene, *args, **kwargs):
        calls.append(scene)
        return real(scene, *args, **kwargs)

    monkeypatch.setattr(wedges_module, "extract_wedges", counting)
    tracer = Tracer(lcorridor, TraceConfig(max_order=1, diffraction=True))
    for rx in RX_M:
        tracer.trace(TX_M, rx)
    tracer.trace(RX_M[0], RX_M[1:])
    assert len(calls) == 1, f"wedges extracted {len(calls)} times for one tracer"


@pytest.mark.parametrize("value", ["yes", 1, None])
def test_the_switch_is_a_bool_or_shadow(value):
    with pytest.raises(InputError, match="diffraction must be True, False or .shadow."):
        TraceConfig(diffraction=value)
