"""stable_ds_ros.nodes."""
