"""The pure-ML baseline against the physics: fine at home, lost in another building."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("sklearn")

from raytrack.errors import InputError
from raytrack.learning.baseline import fit_baseline, measurement_vectors
from raytrack.learning.features import LINK_FEATURES
from raytrack.learning.scorecard import ScorecardConfig, make_case, run_learned, run_physics, score_track

CFG = ScorecardConfig(maps=("shoebox", "office"), seconds=8.0, train_points=300, particles=600, seed=1)


@pytest.fixture(scope="module")
def cases():
    return {name: make_case(name, CFG) for name in CFG.maps}


def test_measurement_vectors_pad_anchor_slots(cases):
    s = cases["shoebox"].train
    X = measurement_vectors(s, 8)
    per = 3 + len(LINK_FEATURES)
    assert X.shape == (s.num_samples, 8 * per)
    np.testing.assert_array_equal(X[0, :3], s.anchors_m[0])
    assert np.isnan(X[:, s.num_anchors * per :]).all(), "slots beyond the map's anchors are missing values"
    assert measurement_vectors(s, 8, cir=False).shape == (s.num_samples, 8 * 5)
    with pytest.raises(InputError, match="slots"):
        measurement_vectors(s, s.num_anchors - 1)


def test_knn_covariance_is_a_covariance(cases):
    s = cases["office"].train
    model = fit_baseline(s, kind="knn", cir=False)
    cov = model.predict_covariance(cases["office"].test)
    assert cov.shape == (cases["office"].test.num_samples, 2, 2)
    assert np.all(np.linalg.eigvalsh(cov) > 0), "neighbour spread plus a floor is positive definite"
    assert fit_baseline(s, kind="boosting", cir=False).predict_covariance(cases["office"].test) is None


def test_pure_ml_generalises_worse_across_maps_than_the_constrained_pf(cases):
    office = cases["office"]
    pf = score_track(office, *run_physics(office, CFG)["pf"])["rmse_m"]
    at_home = run_learned(office, [office.train], CFG, methods=("pure-ml", "pf+ml"))
    away = run_learned(office, [cases["shoebox"].train], CFG, methods=("pure-ml", "pf+ml"))
    ml_home = score_track(office, *at_home["pure-ml"])
    pf_ml_home = score_track(office, *at_home["pf+ml"])["rmse_m"]
    ml_away = score_track(office, *away["pure-ml"])["rmse_m"]
    pf_ml_away = score_track(office, *away["pf+ml"])["rmse_m"]
    assert ml_away > 3 * ml_home["rmse_m"], f"pure ML: {ml_home['rmse_m']:.2f} m at home, {ml_away:.2f} m away"
    assert ml_away > 10 * pf, f"pure ML trained on the shoebox: {ml_away:.2f} m; constrained PF: {pf:.3f} m"
    # the learned *likelihood* is per link and anchor-agnostic: it carries over to the office
    assert pf_ml_away < 1.5 * pf_ml_home, f"pf+ml trained on the shoebox {pf_ml_away:.3f} m, on the office " \
                                          f"{pf_ml_home:.3f} m"
    assert pf_ml_away < ml_away / 10, f"pf+ml trained on the shoebox {pf_ml_away:.3f} m, pure ML {ml_away:.2f} m"
    # and the per-epoch guesses teleport: steps faster than any pedestrian
    assert ml_home["over_v_max"] > 0.2, f"pure ML over v_max on {100 * ml_home['over_v_max']:.0f} % of steps"
