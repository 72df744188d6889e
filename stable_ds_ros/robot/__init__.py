"""stable_ds_ros.robot."""
