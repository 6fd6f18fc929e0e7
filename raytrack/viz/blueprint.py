"""The default layout of a raytrack recording in the Rerun viewer.

Left: the 3-D scene (``world``) above the floor plan (``floorplan``). Right: the time
series (``plots/error``, ``plots/ess``, ``plots/nees`` and any other ``plots/...`` in a
fourth tab) above the channel impulse responses (``plots/cir``). Estimator trails logged
as one segment per epoch (:func:`~raytrack.viz.tracking.log_trail_segment`) are shown over
a sliding window of the last ``trail_steps`` epochs (a per-entity visible time range).
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

from raytrack.errors import InputError
from raytrack.viz.recording import entity_path
from raytrack.viz.tracking import estimate_entities

TRAIL_STEPS = 50
"""Epochs of estimate trail a view shows by default."""

SERIES = (("error", "position error (m)"), ("ess", "effective sample size"), ("nees", "NEES"))
"""``plots/{key}`` families with a tab of their own, and the tab titles."""


def trail_window(steps: int) -> rrb.VisibleTimeRanges:
    """The visible time range of a trail: the last ``steps`` epochs up to the time cursor (``step`` timeline)."""
    if int(steps) < 1:
        raise InputError(f"trail_steps must be >= 1, got {steps}")
    return rrb.VisibleTimeRanges(timeline="step", start=rrb.TimeRangeBoundary.cursor_relative(seq=-int(steps)),
                                 end=rrb.TimeRangeBoundary.cursor_relative(seq=0))


def default_blueprint(anchor_ids: Sequence[str] = (), *, trails: Sequence[str] = (),
                      trail_steps: int = TRAIL_STEPS) -> rrb.Blueprint:
    """The layout :func:`~raytrack.viz.recording.open_recording` sends.

    Parameters
    ----------
    anchor_ids : sequence of str
        Anchors whose CIR (``plots/cir/{anchor}``) gets a tab each; with none, one bar
        chart view shows everything under ``plots/cir``.
    trails : sequence of str
        Estimators whose ``.../trail`` entity holds one segment per epoch: the 3-D and
        floor-plan views show those segments over the last ``trail_steps`` epochs.
    trail_steps : int

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    series = [rrb.TimeSeriesView(name=title, origin=f"plots/{key}") for key, title in SERIES]
    others = ["+ $origin/**", "- plots/cir/**"] + [f"- plots/{key}/**" for key, _ in SERIES]
    series.append(rrb.TimeSeriesView(name="other plots", origin="plots", contents=others))
    cir_title = "CIR (x: delay ns, bar: dB above floor)"
    if anchor_ids:
        cir: rrb.Container | rrb.View = rrb.Tabs(
            *[rrb.BarChartView(name=f"CIR {a}", origin=f"plots/cir/{entity_path(a)}") for a in anchor_ids],
            name=cir_title,
        )
    else:
        cir = rrb.BarChartView(name=cir_title, origin="plots/cir")
    window = trail_window(trail_steps)
    world = {f"{estimate_entities(n)[0]}/trail": window for n in trails}
    plan = {f"{estimate_entities(n)[1]}/trail": window for n in trails}
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="building", origin="world", overrides=world or None),
                rrb.Spatial2DView(name="floor plan", origin="floorplan", overrides=plan or None),
                row_shares=[3, 2],
            ),
            rrb.Vertical(rrb.Tabs(*series, active_tab=0), cir, row_shares=[1, 1]),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )
