"""stable_ds_ros.bags."""
