"""A DDS domain of this process's own, so concurrent test runs and demos never see each other.

A process claims a ``ROS_DOMAIN_ID`` by holding an exclusive ``flock`` on a file named after it
in a folder of the temporary directory; the lock lasts as long as the process (the kernel drops
it when the process ends, however it ends). The node processes it starts inherit the domain
through the environment. Domains 1-101 are the ones whose DDS ports stay below Linux's ephemeral
range (ROS 2 docs, "The ROS_DOMAIN_ID"); 0 is left to the default graph.
"""
from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

#: The domains handed out: 1-101 (see the module docstring).
DOMAINS = range(1, 102)
_held: dict[int, int] = {}  # domain -> file descriptor of its lock, for the process's life


def claim_domain(folder: str | Path | None = None) -> int:
    """Claim a free domain for this process (the same one on a second call) and return it.

    Parameters
    ----------
    folder : str or Path, optional
        Where the lock files live (default ``<tmp>/stable_ds_ros_domains``).

    Raises
    ------
    RuntimeError
        Every domain of :data:`DOMAINS` is held by another process.
    """
    if _held:
        return next(iter(_held))
    folder = Path(folder or Path(tempfile.gettempdir()) / "stable_ds_ros_domains")
    folder.mkdir(parents=True, exist_ok=True)
    first = os.getpid() % len(DOMAINS)  # spread the starting points of concurrent claims
    for k in range(len(DOMAINS)):
        domain = DOMAINS[(first + k) % len(DOMAINS)]
        fd = os.open(folder / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held[domain] = fd
        return domain
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {DOMAINS.start}-{DOMAINS.stop - 1}: every "
                       f"lock in {folder} is held")


def isolate(env: dict | None = None, domain_id: int | None = None) -> dict:
    """``env`` (default ``os.environ``, changed in place) on a domain of its own, on this machine.

    ``domain_id`` None claims one (:func:`claim_domain`); discovery is limited to localhost and
    static peers are dropped, so nothing reaches beyond this machine.

    Raises
    ------
    ValueError
        ``domain_id`` is not an integer of 0-232 (the DDS domains ROS 2 allows).
    """
    env = os.environ if env is None else env
    if domain_id is not None and (not str(domain_id).isdigit() or int(domain_id) > 232):
        raise ValueError(f"ROS_DOMAIN_ID must be an integer of 0-232, got {domain_id!r}")
    env["ROS_DOMAIN_ID"] = str(claim_domain() if domain_id is None else int(domain_id))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    return env
