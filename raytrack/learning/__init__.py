"""Learning: training data from the simulator, a pure-ML baseline, a learned likelihood and a PINN.

* :mod:`~raytrack.learning.features` — per-link measurements and CIR features with ground truth.
* :mod:`~raytrack.learning.baseline` — per-epoch regressor measurements → position (no physics).
* :mod:`~raytrack.learning.likelihood` — learned NLOS probability and range-bias density, as the
  particle filter's per-epoch TOA likelihood.
* :mod:`~raytrack.learning.pinn` — a physics-informed network t → (x, y) (needs torch), with
  :mod:`~raytrack.learning.sdf`, the differentiable signed distance to the walls.
* :mod:`~raytrack.learning.scorecard` — every method on the bundled maps, measured;
  :mod:`~raytrack.learning.report` prints and plots it.

scikit-learn is needed by the baseline and the likelihood, torch by the PINN; neither is
imported by the core of raytrack.
"""
