"""A learned TOA measurement model ``p(τ̂ | x, f)`` from CIR features, for the particle filter.

Per link, with the features ``f`` of :data:`~raytrack.learning.features.LINK_FEATURES`
measured this epoch, the range bias ``b = τ̂ − d(x)/c`` has the density

    p(b | f) = π(f) N(b; μ₀, σ²) + (1 − π(f)) EMG(b − μ₀; σ, m(f))                 (1)

* ``π(f) = P(LOS | f)``: a classifier of the link's LOS label (gradient-boosted trees or
  logistic regression, scikit-learn);
* ``μ₀, σ``: location and spread of the LOS bias (median and 1.4826·MAD of the LOS
  links: the detector's own offset and noise), ``σ`` floored at ``sigma_floor_s``;
* ``EMG(·; σ, m)``: Gaussian(0, σ²) plus an exponential excess of mean ``m(f)`` — the
  NLOS delay — whose mean is regressed on the features of the NLOS links
  (``m(f) = E[b − μ₀ | f, NLOS]``, the exponential's maximum-likelihood mean; gradient-
  boosted trees, floored at ``min_excess_s``).

Eq. (1) is the LOS/NLOS mixture of :mod:`raytrack.tracking.noise` (``mixture_logpdf``,
exponential shape): :meth:`LearnedLikelihood.epoch_likelihood` returns one epoch's
:class:`EpochLikelihood`, a :class:`~raytrack.tracking.likelihood.ToaLikelihood` (and
``LosPrior``) whose ``p_los`` is ``π(f)``, whose NLOS mean is ``m(f)`` and whose offset is
``μ₀``; :func:`run_with_likelihood` hands each epoch's to the particle filter's ``step``
(the features change per epoch; the tracker's model is never touched). With a map prior
(the traced LOS map), ``π`` is fused with the map's per-hypothesis ``P(LOS | x)`` in odds
(Bayes with the classifier's training prior ``π̄`` divided out):

    logit P(LOS | x, f) = logit π(f) + logit P_map(LOS | x) − logit π̄              (2)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raytrack.errors import InputError
from raytrack.learning.features import SampleSet
from raytrack.tracking.likelihood import LosPrior
from raytrack.tracking.noise import exp_gaussian_logpdf, gaussian_logpdf, mixture_logpdf
from raytrack.tracking.results import StepResult, TrackResult

_MAD_TO_SIGMA = 1.4826  # σ of a Gaussian from its median absolute deviation
_P_EPS = 1e-4


def _logit(p: np.ndarray | float) -> np.ndarray:
    p = np.clip(p, _P_EPS, 1.0 - _P_EPS)
    return np.log(p) - np.log1p(-p)


def link_table(samples: SampleSet | list[SampleSet]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Detected links of one or more sample sets, flattened.

    Returns
    -------
    features : (K, F) float64
    los : (K,) bool
    bias_s : (K,) float64
    """
    sets = [samples] if isinstance(samples, SampleSet) else list(samples)
    if not sets:
        raise InputError("no sample sets given")
    feats, los, bias = [], [], []
    for s in sets:
        ok = np.isfinite(s.toa_s)
        feats.append(s.link_features()[ok])
        los.append(s.los[ok])
        bias.append(s.bias_s[ok])
    return np.concatenate(feats), np.concatenate(los), np.concatenate(bias)


@dataclass(frozen=True, slots=True)
class EpochLikelihood:
    """The learned model evaluated on one epoch's features: a ``ToaLikelihood`` and ``LosPrior``.

    Attributes
    ----------
    p_los : (M,) float64
        ``π(f_m)`` per anchor (0.5 where the anchor reported nothing).
    excess_mean_s : (M,) float64
        ``m(f_m)``: mean NLOS excess delay.
    offset_s : float
        ``μ₀``, subtracted from every TOA residual.
    sigma_s : float
        ``σ`` of eq. (1).
    prior : LosPrior or None
        Map prior fused by eq. (2).
    prior_los_rate : float
        ``π̄``, the training share of LOS links.
    """

    p_los: np.ndarray
    excess_mean_s: np.ndarray
    offset_s: float
    sigma_s: float
    prior: LosPrior | None = None
    prior_los_rate: float = 0.5

    def _fused(self, xy: np.ndarray) -> np.ndarray:
        n = len(np.atleast_2d(xy))
        p = np.broadcast_to(self.p_los, (n, len(self.p_los)))
        if self.prior is None:
            return p
        _, p_map = self.prior.los_and_bias(xy)
        z = _logit(p) + _logit(np.asarray(p_map, dtype=np.float64)) - _logit(self.prior_los_rate)  # eq. (2)
        return 1.0 / (1.0 + np.exp(-z))

    def los_and_bias(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(mean_bias_s (n, M), p_los (n, M))`` for ``(n, 2)`` hypotheses (the ``LosPrior``)."""
        p = self._fused(xy)
        return np.broadcast_to(self.excess_mean_s, p.shape), p

    def log_pdf(self, xy: np.ndarray, residual_s: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        """Eq. (1) of the residuals ``(n, K)`` of anchors ``anchors (K,)`` (the ``ToaLikelihood``)."""
        idx = np.asarray(anchors, dtype=np.int64)
        p = np.ascontiguousarray(self._fused(xy)[:, idx])
        r = np.asarray(residual_s, dtype=np.float64) - self.offset_s
        return mixture_logpdf(r, self.sigma_s, p, self.excess_mean_s[idx], "exponential")


@dataclass(frozen=True, eq=False)
class LearnedLikelihood:
    """Fitted eq. (1). Build with :func:`fit_likelihood`.

    Attributes
    ----------
    classifier : sklearn classifier
        ``predict_proba`` on ``(K, F)`` features; column 1 is ``P(LOS)``.
    excess_regressor : sklearn regressor or None
        ``m(f)`` on ``(K, F)``; None: the constant ``excess_mean_s``.
    offset_s, sigma_s : float
        ``μ₀``, ``σ``.
    excess_mean_s : float
        Mean NLOS excess over the training set.
    min_excess_s : float
    los_rate : float
        ``π̄``.
    num_links : int
        Training links.
    """

    classifier: object
    excess_regressor: object | None
    offset_s: float
    sigma_s: float
    excess_mean_s: float
    min_excess_s: float
    los_rate: float
    num_links: int

    def p_los(self, features: np.ndarray) -> np.ndarray:
        """``(K,)`` ``π(f)`` for ``(K, F)`` features (rows with a NaN range: 0.5)."""
        f = np.atleast_2d(np.asarray(features, dtype=np.float64))
        out = np.full(len(f), 0.5)
        ok = np.isfinite(f[:, 0])
        if ok.any():
            proba = self.classifier.predict_proba(f[ok])  # type: ignore[attr-defined]
            classes = list(self.classifier.classes_)  # type: ignore[attr-defined]
            out[ok] = proba[:, classes.index(True)] if True in classes else 0.0
        return out

    def excess_mean(self, features: np.ndarray) -> np.ndarray:
        """``(K,)`` ``m(f)`` in seconds."""
        f = np.atleast_2d(np.asarray(features, dtype=np.float64))
        out = np.full(len(f), self.excess_mean_s)
        ok = np.isfinite(f[:, 0])
        if self.excess_regressor is not None and ok.any():
            out[ok] = self.excess_regressor.predict(f[ok]) * 1e-9  # type: ignore[attr-defined]  # fitted in ns
        return np.maximum(out, self.min_excess_s)

    def log_density(self, bias_s: np.ndarray, features: np.ndarray) -> np.ndarray:
        """Eq. (1): ``log p(b | f)``, ``(K, n)`` for ``(K, F)`` features and ``(n,)`` biases (1/s)."""
        b = np.asarray(bias_s, dtype=np.float64).reshape(1, -1) - self.offset_s
        p = self.p_los(features)[:, None]
        m = self.excess_mean(features)[:, None]
        return mixture_logpdf(np.broadcast_to(b, (len(p), b.shape[1])).copy(), self.sigma_s, p, m, "exponential")

    def class_log_densities(self, bias_s: np.ndarray, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(log N(b; μ₀, σ²), log EMG(b − μ₀))``, each ``(K, n)``: the two components of eq. (1)."""
        b = np.asarray(bias_s, dtype=np.float64).reshape(1, -1) - self.offset_s
        m = self.excess_mean(features)[:, None]
        los = np.broadcast_to(gaussian_logpdf(b, self.sigma_s), (len(m), b.shape[1]))
        return los, exp_gaussian_logpdf(np.broadcast_to(b, (len(m), b.shape[1])), self.sigma_s, m)

    def epoch_likelihood(self, link_features: np.ndarray, prior: LosPrior | None = None) -> EpochLikelihood:
        """One epoch's likelihood from its ``(M, F)`` link features (NaN rows: not measured)."""
        return self.epoch_likelihoods(np.asarray(link_features, dtype=np.float64)[None], prior)[0]

    def epoch_likelihoods(self, link_features: np.ndarray, prior: LosPrior | None = None) -> list[EpochLikelihood]:
        """One likelihood per epoch from ``(T, M, F)`` link features: the learners run once on all links."""
        f = np.asarray(link_features, dtype=np.float64)
        if f.ndim != 3:
            raise InputError(f"link_features must be (T, M, F), got shape {f.shape}")
        flat = f.reshape(-1, f.shape[-1])
        p = self.p_los(flat).reshape(f.shape[:2])
        m = self.excess_mean(flat).reshape(f.shape[:2])
        return [EpochLikelihood(p[k], m[k], self.offset_s, self.sigma_s, prior, self.los_rate) for k in range(len(f))]


def fit_likelihood(
    samples: SampleSet | list[SampleSet],
    *,
    classifier: str = "boosting",
    sigma_floor_s: float = 0.3e-9,
    min_excess_s: float = 0.3e-9,
    seed: int = 0,
) -> LearnedLikelihood:
    """Fit eq. (1) on labelled links.

    Parameters
    ----------
    samples : SampleSet or list of SampleSet
    classifier : {"boosting", "logistic"}
        ``HistGradientBoostingClassifier`` (NaN-aware) or a standardised logistic regression.
    sigma_floor_s : float
        Lower bound on the LOS spread ``σ`` (a particle filter with a few thousand
        particles cannot follow a likelihood much narrower than its own spread).
    min_excess_s : float
        Lower bound on ``m(f)``.
    seed : int
        Seeds the tree learners.
    """
    from sklearn.ensemble import HistGradientBoostingClassifier, HistGradientBoostingRegressor
    from sklearn.impute import SimpleImputer
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    X, los, bias = link_table(samples)
    if len(X) < 10:
        raise InputError(f"need at least 10 detected links to fit the likelihood, got {len(X)}")
    b_los = bias[los]
    offset = float(np.median(b_los)) if len(b_los) else 0.0
    sigma = float(_MAD_TO_SIGMA * np.median(np.abs(b_los - offset))) if len(b_los) else sigma_floor_s
    sigma = max(sigma, sigma_floor_s)
    if classifier == "boosting":
        clf = HistGradientBoostingClassifier(max_iter=150, learning_rate=0.1, random_state=seed)
    elif classifier == "logistic":
        clf = make_pipeline(SimpleImputer(strategy="median"), StandardScaler(), LogisticRegression(max_iter=500))
    else:
        raise InputError(f"classifier must be 'boosting' or 'logistic', got {classifier!r}")
    if los.all() or not los.any():
        from sklearn.dummy import DummyClassifier

        clf = DummyClassifier(strategy="prior")  # one class only (e.g. an all-LOS room)
    clf.fit(X, los)
    excess = np.maximum(bias[~los] - offset, min_excess_s)
    reg = None
    mean_excess = float(excess.mean()) if len(excess) else 3 * min_excess_s
    if len(excess) >= 20:
        # squared loss: the conditional mean, i.e. the exponential's maximum-likelihood mean
        reg = HistGradientBoostingRegressor(max_iter=150, learning_rate=0.1, random_state=seed)
        reg.fit(X[~los], excess * 1e9)  # nanoseconds: trees are scale-free, the stopping tolerance is not
    return LearnedLikelihood(clf, reg, offset, sigma, mean_excess, float(min_excess_s), float(los.mean()), len(X))


def run_with_likelihood(
    tracker,
    likelihood: LearnedLikelihood,
    times_s: np.ndarray,
    toa_s: np.ndarray,
    link_features: np.ndarray,
    *,
    prior: LosPrior | None = None,
) -> TrackResult:
    """Run a particle filter whose TOA likelihood is the learned eq. (1), re-evaluated every epoch.

    Parameters
    ----------
    tracker : ParticleFilter
        A fresh filter; each epoch's :class:`EpochLikelihood` goes to its ``step``
        (``likelihood=``), its model is left as it is (build it with
        ``ToaModel(sigma_s=likelihood.sigma_s)`` so its speed-of-light slack matches).
    likelihood : LearnedLikelihood
    times_s : (T,) float64
    toa_s : (T, M) float64
    link_features : (T, M, F) float64
        ``SampleSet.link_features()`` of the same epochs.
    prior : LosPrior, optional
        Map prior of eq. (2).
    """
    toa = np.asarray(toa_s, dtype=np.float64)
    feats = np.asarray(link_features, dtype=np.float64)
    if toa.ndim != 2 or feats.shape[:2] != toa.shape or len(times_s) != len(toa):
        raise InputError(f"times {np.shape(times_s)}, toa {toa.shape} and features {feats.shape} disagree")
    steps: list[StepResult] = [
        tracker.step(float(times_s[k]), toa[k], likelihood=epoch)
        for k, epoch in enumerate(likelihood.epoch_likelihoods(feats, prior))
    ]
    return TrackResult.from_steps(steps)
