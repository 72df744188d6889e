"""The learned vector field: an ELM (Eq. 3-4) whose read-out is stabilised by Alg. 1 (Eq. 6-7)."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

import numpy as np

from .config import LearnerConfig
from .demonstration import Demonstration, check_demonstrations, stack
from .elm import InputLayer, Workspace, as_points, random_input_layer, ridge_readout
from .lyapunov import CANDIDATES
from .lyapunov_fit import Progress, fit_lyapunov, prepare_data
from .modelfile import ModelFileError, load_model_file, save_model_file
from .qp import SampledConstraintQP
from .region import sampling_box
from .sampling import Candidates, Scored, draw_candidates, sampling_loop


class StableDS:
    """``x' = v(x)``: ELM vector field with attractor ``target``, optionally with its candidate L.

    Attributes
    ----------
    layer : InputLayer
        Fixed random input layer (R hidden neurons).
    readout : ndarray, shape (d, R)
        ``W^out``; velocities are ``speed_scale * W^out h(x)``.
    speed_scale : float
        Largest demonstrated speed; the read-out is fitted to velocities divided by it.
    target : ndarray, shape (d,)
    region : ndarray, shape (2, d)
        Omega, ``[lower; upper]``.
    candidate : Lyapunov candidate or None
        None for the unconstrained ELM of :func:`fit_elm`.
    config : LearnerConfig
    info : dict
        Training figures (iterations, constraint samples, seconds per stage, satisfaction, M).
    """

    def __init__(self, layer: InputLayer, readout: np.ndarray, speed_scale: float,
                 target: np.ndarray, region: np.ndarray, candidate, config: LearnerConfig,
                 info: dict):
        self.layer = layer
        self.readout = readout
        self.speed_scale = float(speed_scale)
        self.target = target
        self.region = region
        self.candidate = candidate
        self.config = config
        self.info = info

    @property
    def n_dims(self) -> int:
        return int(self.target.shape[0])

    def velocity(self, X) -> np.ndarray:
        """``v(x)`` of Eq. 3 for ``X`` of shape (n, d) (or one point (d,)); returns (n, d)."""
        H = self.layer.hidden(as_points(X, self.n_dims))
        return (H @ self.readout.T) * self.speed_scale

    def _require_candidate(self):
        if self.candidate is None:
            raise ValueError("this model is an unconstrained ELM (fit_elm) and has no Lyapunov "
                             "candidate")
        return self.candidate

    def lyapunov(self, X) -> np.ndarray:
        """The candidate ``L(x)``, shape (n,)."""
        return self._require_candidate().value(X)

    def lyapunov_gradient(self, X) -> np.ndarray:
        """``grad L(x)``, shape (n, d)."""
        return self._require_candidate().gradient(X)

    def lyapunov_derivative(self, X) -> np.ndarray:
        """``L-dot(x) = grad L(x)^T v(x)`` of Eq. 6, shape (n,)."""
        X = as_points(X, self.n_dims)
        return np.einsum("ni,ni->n", self.lyapunov_gradient(X), self.velocity(X))

    # -- files ---------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write the model as ``.npz`` + JSON metadata (see :mod:`.modelfile`), atomically."""
        arrays = self.layer.to_arrays("ds_")
        arrays.update(ds_readout=self.readout, target=self.target, region=self.region)
        meta = {"speed_scale": self.speed_scale, "config": self.config.to_dict(),
                "info": _jsonable(self.info), "candidate": None}
        if self.candidate is not None:
            arrays.update(self.candidate.to_arrays())
            meta["candidate"] = {"kind": self.candidate.kind,
                                 "info": _jsonable(self.candidate.info)}
        return save_model_file(path, "stable_ds", arrays, meta)

    @classmethod
    def load(cls, path) -> "StableDS":
        """Read a model written by :meth:`save`; raises ModelFileError on any inconsistency."""
        arrays, meta = load_model_file(path, kind="stable_ds")
        try:
            layer = InputLayer.from_arrays(arrays, "ds_")
            readout = np.asarray(arrays["ds_readout"], dtype=float)
            target = np.asarray(arrays["target"], dtype=float)
            region = np.asarray(arrays["region"], dtype=float)
            d, R = layer.n_dims, layer.n_hidden
            if readout.shape != (d, R) or target.shape != (d,) or region.shape != (2, d):
                raise ValueError(f"ds_readout {readout.shape}, target {target.shape} and region "
                                 f"{region.shape} do not fit a {d}-D layer of {R} neurons")
            config = LearnerConfig.from_dict(meta["config"])
            candidate = None
            if meta.get("candidate") is not None:
                kind = meta["candidate"]["kind"]
                if kind not in CANDIDATES:
                    raise ValueError(f"unknown candidate kind {kind!r}")
                candidate = CANDIDATES[kind].from_arrays(arrays, target, region,
                                                         meta["candidate"].get("info", {}))
            return cls(layer, readout, float(meta["speed_scale"]), target, region, candidate,
                       config, meta.get("info", {}))
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"model file {str(path)!r} is inconsistent: {exc}") from exc


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _prepare(demos, target, config, region):
    demos, X, V, target, region, config = prepare_data(demos, target, config, region)
    speed = float(np.max(np.linalg.norm(V, axis=1)))
    if speed <= 0:
        raise ValueError("the demonstrations have zero velocity everywhere")
    return demos, X, V, target, region, config, speed


def fit_elm(demos: Sequence[Demonstration], config: LearnerConfig | None = None, seed: int = 0,
            target=None, region=None) -> StableDS:
    """The unconstrained ELM of Fig. 3: ridge read-out (Eq. 4), no stability constraint."""
    t0 = time.perf_counter()
    demos, X, V, target, region, config, speed = _prepare(demos, target, config, region)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2]))
    layer = random_input_layer(region, config.n_hidden, config.weight_range, config.bias_range, rng)
    readout = ridge_readout(layer.hidden(X), V / speed, config.ridge)
    info = {"seconds_ds": time.perf_counter() - t0, "iterations": 0, "constraint_samples": 0}
    return StableDS(layer, readout, speed, target, region, None, config, info)


def fit_stable_ds(demos: Sequence[Demonstration], candidate, config: LearnerConfig | None = None,
                  seed: int = 0, progress: Progress | None = None) -> StableDS:
    """Alg. 1: the read-out of Eq. 7, ridge regression s.t. ``v(x*) = 0`` and sampled L-dot < 0.

    Starting from the ridge solution with the equalities ``v(x*) = 0``, each iteration draws
    ``n_candidates`` points uniformly in the sampling box S (:func:`.region.sampling_box`;
    outside the ball of ``exclude_radius`` around x*), counts those with ``L-dot(u) = grad L(u)^T v(u) < 0`` (Eq. 6), stops when more than
    ``satisfaction`` of them do, and otherwise adds the most violating point as the constraint
    ``(grad L(u) / |grad L(u)|)^T v(u) / s <= -gamma r`` (``s`` the speed scale, ``r`` the unit-box
    distance to x*) and solves the QP again, warm-started. ``points_per_iteration > 1`` adds the
    worst point of each of that many slices of the candidates (see ``LearnerConfig``).

    Parameters
    ----------
    demos : sequence of Demonstration
    candidate : Lyapunov candidate
        From :func:`fit_lyapunov`; supplies ``target`` and ``region``.
    config : LearnerConfig, optional
    seed : int
    progress : callable, optional
        ``progress("ds", iteration, n_constraints, satisfaction)``.
    """
    t0 = time.perf_counter()
    demos, X, V, target, region, config, speed = _prepare(demos, candidate.target, config,
                                                          candidate.region)
    d = X.shape[1]
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2]))
    layer = random_input_layer(region, config.n_hidden, config.weight_range, config.bias_range, rng)
    R = layer.n_hidden
    H = layer.hidden(X)
    n = X.shape[0]
    gram = np.kron(np.eye(d), H.T @ H / n)  # mean squared error: see ridge_readout
    linear = (H.T @ (V / speed)).T.reshape(-1) / n  # output-major: w[i*R:(i+1)*R] = W^out[i]
    h_star = layer.hidden(target[None, :])[0]
    qp = SampledConstraintQP(gram, linear, config.ridge, np.kron(np.eye(d), h_star),
                             eps=config.osqp_eps, name="stable read-out (Alg. 1)",
                             solver=config.qp_solver)
    box = sampling_box(candidate, region, config.sampling_margin)
    result = sampling_loop(
        qp, [DecreaseConstraint(layer, candidate, config.constraint_margin)],
        lambda: draw_candidates(box, region, target, config.n_candidates, config.exclude_radius,
                                rng),
        config.satisfaction, config.max_iterations, config.points_per_iteration,
        None if progress is None else (lambda k, n, f: progress("ds", k, n, f)),
        max_seconds=config.max_seconds)
    w, k, fraction = result.readout, result.iterations, result.fractions[0]
    info = {"iterations": k, "draws": result.draws, "constraint_samples": qp.n_constraints,
            "exact_solves": qp.n_exact,
            "satisfaction": fraction,
            "seconds_ds": time.perf_counter() - t0,
            "seconds_lyapunov": float(candidate.info.get("seconds", 0.0)),
            "lyapunov": dict(candidate.info)}
    info["seconds"] = info["seconds_ds"] + info["seconds_lyapunov"]
    return StableDS(layer, w.reshape(d, R), speed, target, region, candidate, config, info)


class DecreaseConstraint:
    """Eq. 6 as a sampled family: ``(grad L / |grad L|)^T W^out h(u) < 0`` (speed scale left out)."""

    def __init__(self, layer: InputLayer, candidate, gamma: float):
        self.layer, self.candidate, self.gamma = layer, candidate, gamma
        # The candidate's hidden states are scratch (gradient_fast returns a new array), so
        # the vector field's hidden states may take the same buffer afterwards.
        self._workspace = Workspace()

    @staticmethod
    def _unit(G):
        return G / np.maximum(np.linalg.norm(G, axis=1, keepdims=True), np.finfo(G.dtype).tiny)

    def _direction(self, points):
        return self._unit(self.candidate.gradient(points))

    def prepare(self, cand: Candidates) -> Scored:
        fast = getattr(self.candidate, "gradient_fast", None)
        if fast is not None:
            G = fast(cand.points, workspace=self._workspace)  # (d, n) float32
        else:
            G = self._direction(cand.points).T.astype(np.float32)
        G /= np.maximum(np.linalg.norm(G, axis=0), np.finfo(np.float32).tiny)
        features = (G, self.layer.hidden_fast(cand.points, workspace=self._workspace))
        return Scored(cand.points, self.gamma * cand.radius, features)

    def value(self, features, w):
        G, H = features
        W = w.reshape(G.shape[0], -1).astype(np.float32)
        total = G[0] * (W[0] @ H)
        for i in range(1, G.shape[0]):
            total += G[i] * (W[i] @ H)
        return total

    def rows(self, points, margin):
        G, H = self._direction(points), self.layer.hidden(points)
        rows = (G[:, :, None] * H[:, None, :]).reshape(points.shape[0], -1)
        return rows, np.full(points.shape[0], -np.inf), -margin

    def exact(self, points, w):
        return self.rows(points, np.zeros(points.shape[0]))[0] @ w


def learn(demos: Sequence[Demonstration], target=None, candidate: str = "elm",
          config: LearnerConfig | None = None, seed: int = 0, region=None,
          progress: Progress | None = None) -> StableDS:
    """Both stages: fit the candidate (``"quadratic"``, ``"matrix"`` or ``"elm"``), then Alg. 1.

    ``target`` None means the mean end point of the demonstrations. The returned model's
    ``info`` also holds the violation M (Eq. 12) of its candidate on the data.
    """
    from .metrics import violation

    cand = fit_lyapunov(demos, target, kind=candidate, config=config, seed=seed, region=region,
                        progress=progress)
    model = fit_stable_ds(demos, cand, config=config, seed=seed, progress=progress)
    X, V = stack(check_demonstrations(demos))
    model.info["violation"] = violation(cand.gradient, X, V, model.region)
    model.info["candidate"] = candidate
    return model
