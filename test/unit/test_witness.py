"""Proof-carrying models: a certificate's witness is accepted when genuine, refused when altered."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from stable_ds_ros.cli.certify import main as certify_main
from stable_ds_ros.learn_job import LearnOptions, learn_model, load_demonstrations, save_model
from stable_ds_ros.learning import StableDS, certificate_gate, certify_and_repair
from stable_ds_ros.learning.bounds import (
    SigmoidField,
    SigmoidScalar,
    fermi_derivatives,
    fermi_peaks_near,
)
from stable_ds_ros.learning.lasa import load_lasa
from stable_ds_ros.learning.modelfile import load_model_file, save_model_file
from stable_ds_ros.learning.taylor import affine_lyapunov_lower, taylor_lie_bounds
from stable_ds_ros.learning.witness import BALL, COARSE, FIRST, SECOND, Partition, Witness
from stable_ds_ros.learning.witness_check import check_witness, rebuild_boxes, tiling_error
from stable_ds_ros.nodes.controller_model import load_model

ICUB = Path(__file__).resolve().parents[2] / "bags" / "icub_kinesthetic"


@pytest.fixture(scope="module")
def proven():
    """``{name: (model, certificate)}``: two LASA shapes, learned, repaired and proven as the
    learner does, with a witness."""
    out = {}
    for name in ("Angle", "Sshape"):
        model, cert = certify_and_repair(load_lasa(name, subsample=2), candidate="elm",
                                         max_seconds=60)
        assert cert.proven and cert.witness is not None, cert.summary()
        out[name] = (model, cert)
    return out


@pytest.fixture(scope="module")
def bag_model(tmp_path_factory):
    """The bundled bag learned as ``stable-ds-learn --bag bags/icub_kinesthetic`` does."""
    options = LearnOptions()
    demos, figures = load_demonstrations(ICUB, options)
    result = learn_model(demos, options, figures=figures, evaluate=False)
    return save_model(result, tmp_path_factory.mktemp("bag") / "icub.npz")


def _fields(model):
    return SigmoidField.from_model(model), SigmoidScalar.from_candidate(model.candidate)


def _with_decrease(witness, **changes) -> Witness:
    return replace(witness, decrease=replace(witness.decrease, **changes))


def _drop(part: Partition, k: int, **rows) -> dict:
    keep = np.arange(part.n_boxes) != k
    out = {"depth": part.depth[keep], "tag": part.tag[keep], "index": part.index[keep]}
    for name, row in rows.items():
        out[name] = np.concatenate([out[name], [row]]) if np.ndim(row) == 0 \
            else np.vstack([out[name], row[None]])
    return out


@pytest.mark.parametrize("name", ["Angle", "Sshape"])
def test_genuine_witness_is_accepted_and_survives_the_file(proven, name, tmp_path):
    model, cert = proven[name]
    check = check_witness(model, cert.witness)
    assert check.ok, check.reason
    assert check.level == cert.level > 0 and check.residual_radius <= cert.residual_radius
    assert check.boxes < cert.boxes  # no search: only the boxes the search ended with
    loaded = StableDS.load(model.save(tmp_path / f"{name}.npz"))
    info = certificate_gate(loaded)  # the controller's gate (its load_model takes 3-D fields)
    stored = loaded.report.certificate.witness
    assert info["proven"] and "witness checked" in info["result"]
    for a, b in ((stored.decrease, cert.witness.decrease),
                 (stored.faces[3], cert.witness.faces[3])):
        assert np.array_equal(a.rows(), b.rows()) and np.array_equal(a.axes, b.axes)


def test_bundled_bag_model_carries_a_witness_the_controller_accepts(bag_model, tmp_path):
    model, info = load_model(str(bag_model))
    assert info["proven"] and "witness checked" in info["result"], info
    # The witness holds what "proven" claims, on fresh points outside the residual ball.
    cert = model.report.certificate
    U = np.random.default_rng(1).uniform(*cert.region, size=(50_000, 3))
    r = np.linalg.norm(2.0 * (U - model.target) / (cert.region[1] - cert.region[0]), axis=1)
    U = U[r > cert.residual_radius]
    assert np.all(model.lyapunov_derivative(U) < 0) and np.all(model.lyapunov(U) > 0)


def test_a_moved_goal_keeps_a_witness_that_holds(proven):
    model, cert = proven["Sshape"]
    moved = model.translated(model.target + np.array([7.0, -3.0]))
    check = check_witness(moved, moved.report.certificate.witness)
    assert check.ok, check.reason
    assert not check_witness(moved, cert.witness).ok  # the unmoved one is for another Omega


def test_a_removed_box_is_refused(proven):
    model, cert = proven["Angle"]
    part = cert.witness.decrease
    k = int(np.random.default_rng(0).integers(part.n_boxes))
    check = check_witness(model, _with_decrease(cert.witness, **_drop(part, k)))
    assert not check.ok and "do not tile" in check.reason and "missing" in check.reason


def test_a_shrunk_box_is_refused(proven):
    model, cert = proven["Angle"]
    part = cert.witness.decrease
    rng = np.random.default_rng(1)
    k = int(rng.choice(np.flatnonzero(part.depth < part.axes.shape[0])))
    axis = part.axes[part.depth[k]]
    child = part.index[k].copy()
    child[axis] = 2 * child[axis] + int(rng.integers(2))  # one half of the box
    check = check_witness(model, _with_decrease(cert.witness, **_drop(
        part, k, depth=part.depth[k] + 1, tag=part.tag[k], index=child)))
    assert not check.ok and "volumes sum" in check.reason


def test_an_overlapping_box_is_refused(proven):
    model, cert = proven["Sshape"]
    part = cert.witness.decrease
    # Move a box onto another of its size: the volumes still add up, two boxes overlap.
    deepest = np.flatnonzero(part.depth == part.depth.max())
    index = part.index.copy()
    index[deepest[0]] = index[deepest[1]]
    check = check_witness(model, _with_decrease(cert.witness, index=index))
    assert not check.ok and "overlap" in check.reason


def _parents(part: Partition) -> np.ndarray:
    """Rows ``[depth - 1, parent index...]`` of every box."""
    axis = part.axes[np.maximum(part.depth - 1, 0)]
    index = part.index.copy()
    rows = np.arange(part.n_boxes)
    index[rows, axis] //= 2
    return np.column_stack([part.depth - 1, index])


def test_a_bound_claimed_where_it_does_not_hold_is_refused(proven):
    model, cert = proven["Angle"]
    witness = cert.witness
    part = witness.decrease
    field, lyap = _fields(model)
    centre, half = rebuild_boxes(part, *witness.region)
    rest = np.flatnonzero(part.tag != BALL)
    _, first, second = taylor_lie_bounds(field, lyap, centre[rest], half[rest])
    # The box's bound of the other order is on the wrong side of zero: claim that one.
    wrong = rest[(first >= 0) & (second < 0)][:1]
    assert wrong.size, "expected a box proven by the second-order bound only"
    tag = part.tag.copy()
    tag[wrong] = FIRST
    check = check_witness(model, _with_decrease(witness, tag=tag))
    assert not check.ok and "named L-dot bound" in check.reason
    # Two sibling boxes merged into their parent, which the search had to split: its bound
    # is >= 0 (checked here independently), so the merged witness must be refused.
    parents = _parents(part)
    key, count = np.unique(parents, axis=0, return_counts=True)
    pair = next(k for k, c in zip(key, count)
                if c == 2 and np.all(part.tag[np.all(parents == k, axis=1)] != BALL))
    merged = Partition(part.axes, pair[:1], np.array([SECOND]), pair[None, 1:])
    pc, ph = rebuild_boxes(merged, *witness.region)
    _, pf, ps = taylor_lie_bounds(field, lyap, pc, ph)
    assert min(pf[0], ps[0]) >= 0
    keep = ~np.all(parents == pair, axis=1)
    check = check_witness(model, _with_decrease(
        witness, depth=np.r_[part.depth[keep], pair[0]], tag=np.r_[part.tag[keep], SECOND],
        index=np.vstack([part.index[keep], pair[1:]])))
    assert not check.ok and "named L-dot bound" in check.reason


def test_a_box_claimed_inside_the_local_ball_is_refused(proven):
    model, cert = proven["Sshape"]
    tag = cert.witness.decrease.tag.copy()
    tag[np.flatnonzero(tag != BALL)[0]] = BALL
    check = check_witness(model, _with_decrease(cert.witness, tag=tag))
    assert not check.ok and "local ball" in check.reason


def test_a_raised_boundary_level_is_refused(proven):
    model, cert = proven["Angle"]
    region = cert.region
    level = 3.0 * cert.level
    # Points of the boundary with L below the raised level exist: refusing is required.
    t = np.linspace(region[0, 0], region[1, 0], 2001)
    edge = np.column_stack([t, np.full_like(t, region[0, 1])])
    edges = np.vstack([edge, edge.copy()])
    edges[len(t):, 1] = region[1, 1]
    sides = np.vstack([np.column_stack([np.full_like(u, x), u]) for x in region[:, 0]
                       for u in [np.linspace(region[0, 1], region[1, 1], 2001)]])
    assert model.lyapunov(np.vstack([edges, sides])).min() < level
    check = check_witness(model, replace(cert.witness, level=level))
    assert not check.ok and "boundary" in check.reason


def test_a_field_coefficient_changed_after_witnessing_is_refused(proven, tmp_path):
    model, cert = proven["Angle"]
    readout = model.readout.copy()
    r = int(np.argmax(np.abs(readout[0])))
    readout[0, r] *= 1.02
    altered = StableDS(model.layer, readout, model.speed_scale, model.target, model.region,
                       model.candidate, model.config, model.report)
    # v(x*) is no longer 0, so L-dot > 0 next to x* along D^2 L(x*) v(x*): not stable.
    field, lyap = _fields(altered)
    v = altered.velocity(model.target[None])[0]
    H = lyap.enclose(model.target[None], np.zeros((1, 2)), 2)[2][0][0]
    step = H @ v
    scale = 2.0 / np.ptp(model.region, axis=0)
    t = np.geomspace(1e-5, 1e-1, 40)
    X = model.target + t[:, None] * step / np.linalg.norm(step * scale)  # |y| = t
    rising = (altered.lyapunov_derivative(X) > 0) & (t > cert.residual_radius)
    assert np.any(rising)
    check = check_witness(altered, cert.witness)
    assert not check.ok and "local decrease" in check.reason
    # The same edit in a file: refused by the controller's gate.
    with pytest.warns(UserWarning, match="differs from the one proven"):
        loaded = StableDS.load(altered.save(tmp_path / "altered.npz"))
    with pytest.raises(ValueError, match="not proven stable.*mismatch"):
        certificate_gate(loaded)


def _rewrite(source: Path, out: Path, edit) -> Path:
    """A copy of a model file whose arrays ``edit`` changes, with the recorded shapes updated
    (as anybody can write a file)."""
    arrays, meta = load_model_file(source)
    return save_model_file(out, meta["kind"], edit(arrays), meta)  # shapes recorded anew


def test_tampered_witness_arrays_are_refused_and_old_files_are_proven_again(proven, tmp_path):
    model, _ = proven["Sshape"]
    path = model.save(tmp_path / "m.npz")
    cut = _rewrite(path, tmp_path / "cut.npz", lambda a: dict(
        a, witness_decrease_boxes=a["witness_decrease_boxes"][1:]))
    with pytest.raises(ValueError, match="witness refused.*do not tile"):
        certificate_gate(StableDS.load(cut))
    old = _rewrite(path, tmp_path / "old.npz", lambda a: {
        k: v for k, v in a.items() if not k.startswith("witness_")})
    loaded = StableDS.load(old)
    info = certificate_gate(loaded, max_seconds=30)
    assert loaded.report.certificate.witness is None
    assert info["proven"] and "proven again" in info["result"]


def test_cli_checks_the_witness_and_proves_on_request(proven, tmp_path, capsys):
    model, _ = proven["Sshape"]
    path = model.save(tmp_path / "m.npz")
    assert certify_main([str(path)]) == 0
    assert "witness ACCEPTED" in capsys.readouterr().out
    cut = _rewrite(path, tmp_path / "cut.npz", lambda a: dict(
        a, witness_decrease_boxes=a["witness_decrease_boxes"][1:]))
    assert certify_main([str(cut)]) == 1
    assert "witness REFUSED" in capsys.readouterr().out
    # The model itself is fine: a proof from scratch says so.
    assert certify_main([str(cut), "--prove", "--max-seconds", "60"]) == 0
    assert "PROVEN" in capsys.readouterr().out


def _random_partition(rng, n_dims, splits):
    """A random k-d tree: split random leaves along the axes' cyclic order."""
    axes = np.tile(np.arange(n_dims), 20)[:40]
    leaves = [(0, np.zeros(n_dims, dtype=np.int64))]
    for _ in range(splits):
        t, idx = leaves.pop(int(rng.integers(len(leaves))))
        if t >= axes.shape[0]:
            leaves.append((t, idx))
            continue
        a = axes[t]
        for bit in (0, 1):
            child = idx.copy()
            child[a] = 2 * idx[a] + bit
            leaves.append((t + 1, child))
    depth = np.array([t for t, _ in leaves])
    index = np.array([i for _, i in leaves]).reshape(-1, n_dims)
    return Partition(axes, depth, np.zeros_like(depth), index)


@pytest.mark.parametrize("n_dims", [1, 2, 3])
def test_tiling_accepts_every_kd_partition_and_refuses_any_edit(n_dims):
    rng = np.random.default_rng(n_dims)
    for _ in range(20):
        part = _random_partition(rng, n_dims, int(rng.integers(1, 60)))
        assert tiling_error(part, n_dims) == ""
        k = int(rng.integers(part.n_boxes))
        keep = np.arange(part.n_boxes) != k
        if part.n_boxes > 1:
            assert tiling_error(replace(part, depth=part.depth[keep], tag=part.tag[keep],
                                        index=part.index[keep]), n_dims)
        twice = np.r_[np.arange(part.n_boxes), k]
        assert tiling_error(replace(part, depth=part.depth[twice], tag=part.tag[twice],
                                    index=part.index[twice]), n_dims)
        moved = part.index.copy()
        moved[k, 0] += 1
        assert tiling_error(replace(part, index=moved), n_dims)


def test_cheap_peaks_bound_the_fermi_derivatives_on_dense_samples():
    rng = np.random.default_rng(4)
    mid = rng.uniform(-12, 12, 4000)
    wide = 10.0 ** rng.uniform(-6, 0.3, 4000)
    a = mid[:, None] + wide[:, None] * np.linspace(-1.0, 1.0, 401)[None]
    f, s, f2, f3 = fermi_derivatives(a, 3)
    f4 = s * (1 - 2 * f) * (1 - 12 * s)
    s_mid = fermi_derivatives(mid, 1)[1]
    p2, p3 = fermi_peaks_near(s_mid, wide, 2)
    q3, q4 = fermi_peaks_near(s_mid, wide, 3)
    for sample, bound in ((f2, p2), (f3, p3), (f3, q3), (f4, q4)):
        assert np.all(np.abs(sample).max(axis=1) <= bound)


def test_coarse_bounds_enclose_the_model_on_dense_samples(proven):
    model, cert = proven["Sshape"]
    field, lyap = _fields(model)
    rng = np.random.default_rng(5)
    part = cert.witness.decrease
    pick = rng.choice(np.flatnonzero(part.tag & COARSE), 40, replace=False)
    centre, half = rebuild_boxes(part, *cert.witness.region)
    centre, half = centre[pick], half[pick] * 4.0  # larger boxes: the bounds need not be < 0
    _, first, second = taylor_lie_bounds(field, lyap, centre, half, coarse=True)
    _, lower = affine_lyapunov_lower(lyap, centre, half, coarse=True)
    for k in range(len(pick)):
        X = centre[k] + half[k] * rng.uniform(-1, 1, size=(500, 2))
        assert model.lyapunov_derivative(X).max() <= min(first[k], second[k])
        assert model.lyapunov(X).min() >= lower[k]
