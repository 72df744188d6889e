"""Learning stable dynamical systems (numpy, scipy, osqp; never rclpy).

Neumann, Lemme & Steil (IROS 2013): an ELM vector field (Eq. 3-4) whose read-out is stabilised
by sampled Lyapunov constraints (Eq. 6-7, Alg. 1) of a candidate L_q, L_P (Eq. 8-10) or a
learned L_ELM (Eq. 13-15, Alg. 2); the SEDS baseline; an ex-post stability certificate.

The names below are imported on first use (module ``__getattr__``, PEP 562): importing the
package, or one of its modules, loads no module a caller does not use (the tuner, SEDS and the
certificate bring scipy modules whose import costs more than a fit).
"""
from __future__ import annotations

import sys
import types

from .. import lazy_exports

_HOME = {
    "Certificate": "certificate", "certify": "certify", "LearnerConfig": "config",
    "Demonstration": "demonstration", "ElmCandidate": "lyapunov",
    "MatrixCandidate": "lyapunov", "QuadraticCandidate": "lyapunov",
    "fit_lyapunov": "lyapunov_fit", "ModelFileError": "modelfile", "ConstraintError": "qp",
    "certify_and_repair": "repair", "refit_with_points": "repair", "FitReport": "report",
    "SEDSModel": "seds", "fit_seds": "seds", "StableDS": "stable_ds", "fit_elm": "stable_ds",
    "fit_stable_ds": "stable_ds", "learn": "stable_ds", "TuneResult": "tune", "tune": "tune",
    "certificate_gate": "verify", "verify_model": "verify",
}

__all__ = sorted(_HOME)


class _Package(types.ModuleType):
    """Keeps ``certify`` and ``tune`` the functions: importing the submodules of those names
    sets the package attribute to the module; the attribute stays the function."""

    def __setattr__(self, name, value):
        if name in ("certify", "tune") and isinstance(value, types.ModuleType):
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


__getattr__, __dir__ = lazy_exports(__name__, _HOME, globals())
