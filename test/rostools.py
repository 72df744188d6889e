"""Helpers shared by the in-process ROS tests."""
import time


def spin_until(executor, condition, timeout=5.0):
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` seconds pass; return it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not condition():
        executor.spin_once(timeout_sec=0.02)
    return condition()
