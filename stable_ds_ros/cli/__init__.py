"""stable_ds_ros.cli."""
