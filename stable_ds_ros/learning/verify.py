"""Checking a loaded model's certificate before it drives a robot (ROS-free; the controller
node calls :func:`certificate_gate`)."""
from __future__ import annotations

import numpy as np

from .certificate import MISMATCH, UNBOUND
from .certify import certify
from .witness_check import check_witness


def stored_certificate(model) -> tuple[bool, str]:
    """What the model's own report says: ``(proven, reason)``. A certificate that does not
    match its model was already marked not proven by :meth:`.stable_ds.StableDS.load`."""
    cert = getattr(getattr(model, "report", None), "certificate", None)
    if cert is None:
        return False, "the model carries no certificate"
    if cert.proven:
        return True, "stored certificate proven and bound to the model"
    return False, f"stored certificate {cert.status}: {cert.reason}"


def verify_model(model, max_seconds: float = 10.0) -> tuple[bool, str]:
    """Prove the model again (:func:`.certify.certify` with its own candidate and region);
    ``(proven, reason)``, whatever its file says.

    Raises
    ------
    ValueError
        ``max_seconds`` not a positive number.
    """
    if isinstance(max_seconds, bool) or not isinstance(max_seconds, (int, float)) \
            or not max_seconds > 0:
        raise ValueError(f"max_seconds must be a number > 0, got {max_seconds!r}")
    if getattr(model, "candidate", None) is None:
        return False, "the model has no Lyapunov candidate to prove it with"
    try:
        cert = certify(model, max_seconds=float(max_seconds), witness=False)
    except (TypeError, ValueError) as exc:
        return False, f"the certificate cannot be computed: {exc}"
    if cert.proven:
        return True, (f"proven again in {cert.seconds:.2f} s ({cert.boxes} boxes, residual "
                      f"radius {cert.residual_radius:.2g})")
    return False, f"re-verification {cert.status} after {cert.seconds:.2f} s: {cert.reason}"


def check_model_witness(model) -> tuple[bool, str]:
    """Check the witness of the model's certificate (:func:`.witness_check.check_witness`)
    and that the certificate claims no more than it proves; ``(proven, reason)``.

    A certificate that does not belong to its model (status ``mismatch`` or ``unbound``: an
    altered file) is refused whatever its witness says.
    """
    cert = getattr(getattr(model, "report", None), "certificate", None)
    witness = getattr(cert, "witness", None)
    if witness is None:
        return False, "the model carries no witness"
    if cert.status in (MISMATCH, UNBOUND) or not cert.proven:
        return False, f"stored certificate {cert.status}: {cert.reason}"
    try:
        check = check_witness(model, witness)
    except (TypeError, ValueError, IndexError) as exc:
        return False, f"the witness cannot be checked: {exc!r}"
    if not check.ok:
        return False, f"witness refused: {check.reason}"
    claims = {"region": np.array_equal(cert.region, witness.region),
              "exclude_radius": cert.exclude_radius == witness.decrease_radius,
              "positive_radius": cert.local.get("positive_radius") == witness.positive_radius,
              "level": cert.level is not None and cert.level <= check.level,
              "residual_radius": cert.residual_radius >= check.residual_radius}
    wrong = sorted(k for k, ok in claims.items() if not ok)
    if wrong:
        return False, f"the certificate claims more than its witness proves: {', '.join(wrong)}"
    return True, (f"witness checked in {check.seconds:.3f} s ({check.boxes} boxes, residual "
                  f"radius {check.residual_radius:.2g})")


def certificate_gate(model, verify: bool = True, max_seconds: float = 10.0,
                     allow_uncertified: bool = False) -> dict:
    """Decide whether a loaded model may be used; the decision as a status dict.

    With ``verify`` the model's witness is checked (:func:`check_model_witness`; a file
    altered after its proof, status ``mismatch``, is refused), or, for a model without one
    (or an older file whose certificate records no digest), the model is proven again
    (:func:`verify_model`); without ``verify`` its stored certificate is taken
    (:func:`stored_certificate`). A model that is not proven is refused unless
    ``allow_uncertified``.

    Returns
    -------
    dict
        ``{"proven": bool, "verified": bool, "accepted": bool, "result": str}``.

    Raises
    ------
    ValueError
        The model is not proven and ``allow_uncertified`` is false; the message is the reason.
    """
    cert = getattr(getattr(model, "report", None), "certificate", None)
    if not verify:
        proven, reason = stored_certificate(model)
        reason = f"not re-verified (verify_certificate false); {reason}"
    elif getattr(cert, "witness", None) is not None and cert.status != UNBOUND:
        proven, reason = check_model_witness(model)
    else:
        proven, reason = verify_model(model, max_seconds)
    if not proven and not allow_uncertified:
        raise ValueError(f"model is not proven stable: {reason} (set allow_uncertified to use "
                         "it anyway)")
    return {"proven": bool(proven), "verified": bool(verify), "accepted": True,
            "result": reason if proven else f"UNCERTIFIED (allowed): {reason}"}
