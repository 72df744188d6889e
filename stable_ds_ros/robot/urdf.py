"""Where the bundled iCub URDF lives, and ``package://`` URIs of URDF files.

The ``example-robot-data`` wheel installs its robots as data under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots/`` and ships no Python module, so the
file is found through the distribution's metadata or the interpreter's install paths, without
``example_robot_data`` loaders (they also load meshes, which we never need).
"""
from __future__ import annotations

import importlib.metadata
import sys
import sysconfig
from pathlib import Path

ICUB_RELATIVE = Path("cmeel.prefix/share/example-robot-data/robots/icub_description/robots/"
                     "icub.urdf")
"""Path of the iCub URDF relative to the site-packages folder holding ``example-robot-data``."""


def _candidates() -> list[Path]:
    found: list[Path] = []
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        found.append(Path(str(dist.locate_file(ICUB_RELATIVE))))
    except importlib.metadata.PackageNotFoundError:
        pass
    for key in ("purelib", "platlib"):
        found.append(Path(sysconfig.get_paths()[key]) / ICUB_RELATIVE)
    found.extend(Path(entry) / ICUB_RELATIVE for entry in sys.path if entry)
    return found


def resolve_package_uri(path: str | Path) -> Path:
    """``path``, or the file a ``package://PACKAGE/REST`` URI names.

    ``package://example-robot-data/robots/...`` is the share folder of the example-robot-data
    wheel (where :func:`icub_urdf_path` is); other packages are looked up in the ament index
    when it is installed. Raises FileNotFoundError naming a package that is not found.
    """
    text = str(path)
    if not text.startswith("package://"):
        return Path(text).expanduser()
    package, _, rest = text[len("package://"):].partition("/")
    if package == "example-robot-data":
        return icub_urdf_path().parents[3] / rest
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(package)) / rest
    except (ImportError, LookupError, ValueError) as exc:
        raise FileNotFoundError(f"{text!r}: package {package!r} not found ({exc})") from exc


def icub_urdf_path() -> Path:
    """Return the path of the iCub URDF installed by ``example-robot-data``.

    Returns
    -------
    pathlib.Path
        Existing ``icub.urdf`` file.

    Raises
    ------
    FileNotFoundError
        If no installed copy is found; the message lists the places searched.
    """
    candidates = _candidates()
    for path in candidates:
        if path.is_file():
            return path
    searched = ", ".join(sorted({str(p) for p in candidates}))
    raise FileNotFoundError(
        f"iCub URDF not found: expected {ICUB_RELATIVE} under the site-packages of "
        f"example-robot-data; searched {searched}"
    )
