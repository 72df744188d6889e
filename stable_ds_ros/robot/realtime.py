"""Real-time scheduling of this process (plain ``os``; never rclpy)."""
from __future__ import annotations

import os


def set_realtime_priority(priority: int) -> str:
    """Run the calling thread (and the threads it starts later) under SCHED_FIFO at ``priority``.

    On a loaded machine the default scheduler may hold a woken loop back for a time slice
    (several ms); a real-time policy wakes it on time. ``priority`` 0 (or less) returns the
    thread to the default scheduler (SCHED_OTHER). SCHED_FIFO needs CAP_SYS_NICE.

    Parameters
    ----------
    priority : int
        1..99 for SCHED_FIFO; <= 0 for SCHED_OTHER.

    Returns
    -------
    str
        "" on success, else the reason the scheduler refused (the thread keeps its policy).
    """
    try:
        if priority <= 0:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        else:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        return str(exc)
    return ""
