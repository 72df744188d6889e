"""Learning stable dynamical systems (numpy, scipy, osqp; never rclpy).

Neumann, Lemme & Steil (IROS 2013): an ELM vector field (Eq. 3-4) whose read-out is stabilised
by sampled Lyapunov constraints (Eq. 6-7, Alg. 1) of a candidate L_q, L_P (Eq. 8-10) or a
learned L_ELM (Eq. 13-15, Alg. 2); the SEDS baseline; an ex-post stability certificate.
"""
from .certificate import Certificate
from .certify import certify
from .config import LearnerConfig
from .demonstration import Demonstration
from .lyapunov import ElmCandidate, MatrixCandidate, QuadraticCandidate
from .lyapunov_fit import fit_lyapunov
from .modelfile import ModelFileError
from .qp import ConstraintError
from .repair import certify_and_repair, refit_with_points
from .report import FitReport
from .seds import SEDSModel, fit_seds
from .stable_ds import StableDS, fit_elm, fit_stable_ds, learn
from .tune import TuneResult, tune
from .verify import certificate_gate, verify_model

__all__ = ["Certificate", "ConstraintError", "Demonstration", "ElmCandidate", "FitReport",
           "LearnerConfig", "MatrixCandidate", "ModelFileError", "QuadraticCandidate",
           "SEDSModel", "StableDS", "TuneResult", "certificate_gate", "certify",
           "certify_and_repair", "fit_elm", "fit_lyapunov", "fit_seds", "fit_stable_ds", "learn",
           "refit_with_points", "tune", "verify_model"]
