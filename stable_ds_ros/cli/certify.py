"""``stable-ds-certify``: prove (or refute) that a learned model is stable on its region Omega.

A file whose certificate carries a witness (:mod:`stable_ds_ros.learning.witness`) is checked
against it (no search) unless ``--prove``, ``--region`` or ``--exclude-radius`` ask for a proof.
Prints the certificate (or the check); exit status 0 if proven, 1 if refused (counterexamples,
the budget ran out, or the witness does not hold), 2 on bad input (missing or inconsistent
model file, malformed region). ``--write`` stores the certificate and its witness in the
model file.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from ..learning.certify import certify
from ..learning.modelfile import ModelFileError
from ..learning.stable_ds import StableDS
from ..learning.verify import check_model_witness


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stable-ds-certify",
        description="Ex-post stability certificate of a stable_ds_ros model over a box.")
    parser.add_argument("model", help="model file (.npz) written by StableDS.save")
    parser.add_argument("--region", type=float, nargs="+", metavar="X",
                        help="box to certify as 2*d numbers: the lower corner then the upper "
                             "corner (default: the model's Omega)")
    parser.add_argument("--max-seconds", type=float, default=60.0,
                        help="time budget (default 60)")
    parser.add_argument("--exclude-radius", type=float, default=None,
                        help="radius of the local ball around x* in unit-box coordinates "
                             "(default: the model's config)")
    parser.add_argument("--json", action="store_true", help="print the certificate as JSON")
    parser.add_argument("--write", action="store_true",
                        help="store the certificate (and its witness) in the model file")
    parser.add_argument("--prove", action="store_true",
                        help="prove from scratch even if the file carries a witness")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        model = StableDS.load(args.model)
    except (OSError, ModelFileError, ValueError) as exc:
        print(f"stable-ds-certify: cannot read model {args.model!r}: {exc}", file=sys.stderr)
        return 2
    region = None
    if args.region is not None:
        d = model.n_dims
        if len(args.region) != 2 * d:
            print(f"stable-ds-certify: --region needs {2 * d} numbers (lower then upper corner "
                  f"of a {d}-D box), got {len(args.region)}", file=sys.stderr)
            return 2
        region = np.reshape(args.region, (2, d))
    witness = getattr(model.report.certificate, "witness", None)
    if witness is not None and not (args.prove or args.write or region is not None
                                    or args.exclude_radius is not None):
        ok, reason = check_model_witness(model)
        if args.json:
            print(json.dumps({**model.report.certificate.to_dict(), "witness_checked": ok,
                              "witness_result": reason}, indent=1))
        else:
            print(model.report.certificate.summary())
            print(f"witness {'ACCEPTED' if ok else 'REFUSED'}: {reason}")
        return 0 if ok else 1
    try:
        cert = certify(model, region=region, exclude_radius=args.exclude_radius,
                       max_seconds=args.max_seconds)
    except (TypeError, ValueError) as exc:
        print(f"stable-ds-certify: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(cert.to_dict(), indent=1) if args.json else cert.summary())
    if args.write:
        model.with_report(model.report.with_changes(certificate=cert)).save(
            args.model, meta=StableDS.load_meta(args.model))
    return 0 if cert.proven else 1


if __name__ == "__main__":
    sys.exit(main())
