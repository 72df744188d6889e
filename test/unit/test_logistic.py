"""The numpy logistic function: within its stated error of an extended-precision reference."""
import subprocess
import sys

import numpy as np
import pytest

from stable_ds_ros.learning import rounding
from stable_ds_ros.learning.logistic import expit


def test_expit_within_eight_units_of_roundoff():
    rng = np.random.default_rng(3)
    a = np.concatenate([rng.uniform(-40.0, 40.0, 200_000), rng.normal(0.0, 3.0, 100_000),
                        np.linspace(-745.0, 745.0, 20_001), [0.0, -0.0]])
    reference = 1.0 / (1.0 + np.exp(-a.astype(np.longdouble)))
    error = np.abs(expit(a).astype(np.longdouble) - reference)
    assert float(error.max()) <= 8.0 * rounding.UNIT
    assert 8.0 * rounding.UNIT < rounding.fermi_error()  # the certificate's allowance covers it


def test_expit_saturates_without_overflow_and_keeps_shape():
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        values = expit(np.array([[-1e308, -800.0], [800.0, np.inf]]))
    np.testing.assert_allclose(values, [[0.0, 0.0], [1.0, 1.0]], rtol=0, atol=1e-300)
    assert expit(0.5).shape == ()
    assert expit([1.0, -1.0]).sum() == pytest.approx(1.0)


@pytest.mark.parametrize("module, absent", [
    ("stable_ds_ros.cli.learn", ("scipy.signal", "scipy.special", "scipy.optimize", "osqp",
                                 "stable_ds_ros.learning.tune", "stable_ds_ros.nodes.learner",
                                 "rclpy", "stable_ds_ros.bags.writer", "scipy.spatial")),
    ("stable_ds_ros.learning", ("stable_ds_ros.learning.certify", "scipy.special")),
])
def test_importing_loads_only_what_the_path_needs(module, absent):
    code = (f"import sys, {module}; print(' '.join(m for m in {absent!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "", f"importing {module} loaded {out}"


def test_lazy_package_names_resolve_to_the_functions():
    import stable_ds_ros.learning.repair  # noqa: F401  (imports the certify submodule)
    from stable_ds_ros.learning import Certificate, certify, tune
    from stable_ds_ros.learning.certificate import Certificate as direct

    assert callable(certify) and callable(tune) and Certificate is direct
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        import stable_ds_ros.learning as learning
        learning.nonsense  # noqa: B018
