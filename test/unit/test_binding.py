"""The certificate is bound to the model it proved: altered files are never read as proven."""
import json
import warnings

import numpy as np
import pytest

from stable_ds_ros.learning import (
    LearnerConfig,
    StableDS,
    certificate_gate,
    certify,
    learn,
    verify_model,
)
from stable_ds_ros.learning.modelfile import load_model_file, save_model_file

from support.stand_ins import linear_demos


@pytest.fixture(scope="module")
def certified(tmp_path_factory):
    model = learn(linear_demos(), candidate="elm",
                  config=LearnerConfig(n_hidden=20, n_candidates=20_000))
    cert = certify(model, max_seconds=20)
    assert cert.proven, cert.summary()
    path = tmp_path_factory.mktemp("bound") / "model.npz"
    model.with_report(model.report.with_changes(certificate=cert)).save(path)
    return path


def _rewrite(source, target, arrays=lambda a: a, meta=lambda m: m):
    """Re-save a model file with its arrays or metadata edited (as a tool unaware of the
    binding would)."""
    a, m = load_model_file(source)
    kind = m.pop("kind")
    for key in ("format", "format_version", "shapes"):
        m.pop(key)
    save_model_file(target, kind, arrays(dict(a)), meta(m))
    return target


def _load_quietly(path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = StableDS.load(path)
    return model, [str(w.message) for w in caught]


def test_a_valid_re_saved_model_keeps_its_proof(certified, tmp_path):
    model, caught = _load_quietly(certified)
    assert not caught and model.report.certificate.proven
    again = model.save(tmp_path / "again.npz")
    loaded, caught = _load_quietly(again)
    assert not caught and loaded.report.certificate.proven
    # A digest of the stored float64 bytes, exact on purpose: the proof binds these bits, and
    # a save and load keeps them (nothing is recomputed).
    assert loaded.report.certificate.digests["ds_readout"] == \
        model.report.certificate.digests["ds_readout"]
    assert certificate_gate(loaded)["proven"]
    ok, reason = verify_model(loaded, max_seconds=20)
    assert ok, reason


def test_altered_arrays_are_not_proven_and_refused(certified, tmp_path):
    def negate(arrays):
        arrays["ds_readout"] = -arrays["ds_readout"]
        return arrays

    path = _rewrite(certified, tmp_path / "negated.npz", arrays=negate)
    with pytest.warns(UserWarning, match="differs from the one proven: ds_readout"):
        model = StableDS.load(path)
    cert = model.report.certificate
    assert not cert.proven and cert.status == "mismatch"
    assert "the file said proven" in cert.reason
    ok, reason = verify_model(model, max_seconds=20)
    assert not ok and "refuted" in reason
    # Its witness is not even checked: the file was altered after its proof.
    with pytest.raises(ValueError, match="not proven stable.*mismatch"):
        certificate_gate(model, max_seconds=20)
    # Without re-verification the stored (mismatched) certificate decides: still refused.
    with pytest.raises(ValueError, match="mismatch"):
        certificate_gate(model, verify=False)
    assert not certificate_gate(model, max_seconds=20, allow_uncertified=True)["proven"]


@pytest.mark.parametrize("edit", ["certified_fraction", "speed_scale", "candidate weights"])
def test_altered_metadata_or_candidate_is_not_proven(certified, tmp_path, edit):
    def meta(m):
        if edit == "certified_fraction":
            m["report"]["certificate"]["certified_fraction"] = 0.5
        elif edit == "speed_scale":
            m["speed_scale"] *= 2.0
        return m

    def arrays(a):
        if edit == "candidate weights":
            a["lyapunov_readout"] = a["lyapunov_readout"] * (1 + 1e-12)
        return a

    path = _rewrite(certified, tmp_path / "edited.npz", arrays=arrays, meta=meta)
    model, caught = _load_quietly(path)
    assert caught and not model.report.certificate.proven
    expected = {"certified_fraction": "seal", "speed_scale": "__meta__",
                "candidate weights": "lyapunov_readout"}[edit]
    assert expected in model.report.certificate.reason


def test_old_file_without_digest_is_unverified(certified, tmp_path):
    def strip(m):
        m["report"]["certificate"].pop("digests")
        m["report"]["certificate"].pop("seal")
        return m

    path = _rewrite(certified, tmp_path / "old.npz", meta=strip)
    model, caught = _load_quietly(path)
    assert any("records no digest" in c for c in caught)
    assert model.report.certificate.status == "unbound" and not model.report.certificate.proven
    with pytest.raises(ValueError, match="unbound"):
        certificate_gate(model, verify=False)
    result = certificate_gate(model, max_seconds=20)  # the proof is done again: accepted
    assert result["proven"] and result["verified"] and "proven again" in result["result"]


def test_certificate_json_round_trip_keeps_the_seal(certified):
    model, _ = _load_quietly(certified)
    cert = model.report.certificate
    assert cert.seal and json.loads(json.dumps(cert.to_dict()))["seal"] == cert.seal
    with pytest.raises(ValueError, match="max_seconds"):
        verify_model(model, max_seconds=0)
    assert np.isfinite(cert.boxes_per_second) and cert.boxes_per_second > 0
