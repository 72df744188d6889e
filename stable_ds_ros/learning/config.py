"""Every knob of the two learning stages, in one frozen dataclass."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields


@dataclass(frozen=True)
class LearnerConfig:
    """Configuration of Alg. 1 (stable read-out) and Alg. 2 (L_ELM), names from the paper.

    Parameters
    ----------
    n_hidden : int
        Hidden neurons R of the vector-field ELM (paper: 100).
    ridge : float
        Ridge parameter eps_RR of Eq. 4 / Eq. 7 (paper: 1e-8).
    n_candidates : int
        Candidate samples N_C drawn uniformly in Omega per iteration (paper: 1e5).
    satisfaction : float
        p: a sampling loop stops once this fraction of the N_C fresh candidates satisfies the
        constraint (the paper leaves p open).
    max_iterations : int
        Upper bound on the iterations of each sampling loop; reaching it raises.
    points_per_iteration : int
        Violating samples added to the pool per iteration. The paper adds one (the most
        violating); more than one takes the most violating sample of each of that many disjoint
        slices of the candidate set, which cuts the iterations with the same worst-first rule.
    weight_range, bias_range : float
        Input weights and biases of the vector-field ELM are drawn uniformly from
        [-range, range]; inputs are first mapped to the unit box [-1, 1]^d of Omega.
    region_margin : float
        Omega is the bounding box of the demonstrations (and the target) enlarged on every side
        by this fraction of its extent.
    sampling_margin : float
        Constraints are sampled in the box S (Alg. 1 and 2 name it S), Omega enlarged on every
        side by this fraction of Omega's extent. A trajectory from a start in Omega may pass
        outside Omega before it reaches x* (L decreases, the distance to Omega's box need not);
        sampling a larger S keeps those paths among constrained points.
    exclude_radius : float
        Radius, in the unit-box coordinates of Omega, of the ball around x* where no constraint
        is sampled (L-dot vanishes at x*, so no strict inequality can hold there).
    constraint_margin : float
        gamma of Alg. 1: a sampled point ``u`` demands ``(grad L / |grad L|)^T v(u) <= -gamma r``
        in units of the largest demonstrated speed, r the unit-box distance to x*. A margin
        well above zero keeps the field from nearly vanishing between samples, where a
        spurious attractor would otherwise form.
    lyapunov_margin : float
        gamma of Alg. 2: sampled points demand ``L(u) >= gamma r**2`` (Eq. 14 b) and
        ``grad L(u)^T (u - x*) >= gamma r**2`` (d); data samples ``grad L^T v <= -gamma r``.
    lyapunov_n_hidden, lyapunov_ridge : int, float
        R and eps_RR of the L_ELM network (paper: 100 and 1e-8).
    lyapunov_input_range : float
        Input weights and biases of the L_ELM network are drawn uniformly from
        [-range, range] (unit-box inputs; the paper gives no range). Steeper features let
        L_ELM follow demonstrations that move away from x* at the price of a slower Alg. 2;
        ``benchmarks/lyapunov_input_range.py`` measures M and time per range (results in
        ``benchmarks/results/lyapunov_input_range.txt``).
    alpha : float
        Smallest admissible eigenvalue of P for L_P (Eq. 9; paper: 0.1).
    osqp_eps : float
        Absolute and relative ADMM tolerance of OSQP before polishing. The returned solution is
        the polished one (the exact KKT point of the active set OSQP found) or, where polishing
        fails, the exact least-distance solve (:func:`.qp.least_distance`).
    qp_solver : str
        Backend of the sampled-constraint QPs (:mod:`.qp`): ``"auto"`` (DAQP, a dependency),
        ``"daqp"``, ``"dual"`` (our incremental dual active set) or
        ``"osqp"``. All return the exact least-distance optimum (``benchmarks/qp_solvers.py``).
    max_seconds : float
        Wall-clock budget of each sampling loop; exceeding it raises ConstraintError naming the
        iteration and the number of constraints (a node must never hang in a fit).
    """

    n_hidden: int = 100
    ridge: float = 1e-8
    n_candidates: int = 100_000
    satisfaction: float = 0.99999
    max_iterations: int = 2000
    points_per_iteration: int = 1
    weight_range: float = 3.0
    bias_range: float = 3.0
    region_margin: float = 0.1
    sampling_margin: float = 0.5
    exclude_radius: float = 0.01
    constraint_margin: float = 0.05
    lyapunov_margin: float = 0.02
    lyapunov_n_hidden: int = 100
    lyapunov_ridge: float = 1e-8
    lyapunov_input_range: float = 3.0
    alpha: float = 0.1
    osqp_eps: float = 1e-4
    max_seconds: float = 300.0
    qp_solver: str = "auto"

    def __post_init__(self):
        ints = {"n_hidden": (1, 100_000), "n_candidates": (1, 10_000_000),
                "max_iterations": (0, 1_000_000), "points_per_iteration": (1, 10_000),
                "lyapunov_n_hidden": (1, 100_000)}
        floats = {"ridge": (0.0, 1e6), "satisfaction": (0.0, 1.0), "weight_range": (0.0, 1e6),
                  "bias_range": (0.0, 1e6), "region_margin": (0.0, 100.0),
                  "sampling_margin": (0.0, 100.0),
                  "exclude_radius": (0.0, 1.0), "constraint_margin": (0.0, 1e3),
                  "lyapunov_margin": (0.0, 1e3),
                  "lyapunov_ridge": (0.0, 1e6), "lyapunov_input_range": (0.0, 1e6),
                  "alpha": (0.0, 1.0), "osqp_eps": (0.0, 1.0),
                  "max_seconds": (0.0, 1e6)}
        for name, (low, high) in ints.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError(f"LearnerConfig.{name} must be an int, got {value!r}")
            if not low <= value <= high:
                raise ValueError(f"LearnerConfig.{name} must be in [{low}, {high}], got {value}")
        for name, (low, high) in floats.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"LearnerConfig.{name} must be a number, got {value!r}")
            if not low <= value <= high:
                raise ValueError(f"LearnerConfig.{name} must be in [{low}, {high}], got {value}")
        for name in ("ridge", "lyapunov_ridge", "weight_range", "lyapunov_input_range",
                     "osqp_eps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"LearnerConfig.{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.satisfaction < 1:
            raise ValueError(f"LearnerConfig.satisfaction must be in (0, 1), "
                             f"got {self.satisfaction}")
        if self.qp_solver not in ("auto", "daqp", "dual", "osqp"):
            raise ValueError("LearnerConfig.qp_solver must be 'auto', 'daqp', 'dual' or 'osqp', "
                             f"got {self.qp_solver!r}")
        if not 0 < self.alpha <= 1:
            raise ValueError(f"LearnerConfig.alpha must be in (0, 1], got {self.alpha}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> LearnerConfig:
        """Config from a dict; unknown keys raise ValueError naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown LearnerConfig field(s) {unknown}; known: {sorted(known)}")
        return cls(**values)
