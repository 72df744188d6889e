"""Learning stable dynamical systems (numpy, scipy, osqp; never rclpy)."""
from .demonstration import Demonstration

__all__ = ["Demonstration"]
