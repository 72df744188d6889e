"""stable_ds_ros: stable movement primitives learned with data-driven Lyapunov candidates."""

__version__ = "0.1.0"
