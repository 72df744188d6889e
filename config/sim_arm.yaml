# Parameters of the simulated arm (stable_ds_sim_arm), in any namespace; load with
#   ros2 run stable_ds_ros sim_arm --ros-args --params-file config/sim_arm.yaml [-r __ns:=/r1]
# Topics (relative; remap to rename): joint_states out, stable_ds_controller/joint_command in,
# ~/push, ~/joint_offset in; /diagnostics.
/**/stable_ds_sim_arm:
  ros__parameters:
    rate: 100.0                   # simulation and joint_states [Hz]
    time_constant: 0.05           # first-order lag [s]
    max_velocity: 3.0             # motor speed cap [rad/s]
    initial_joints: [r_shoulder_pitch, r_shoulder_roll, r_shoulder_yaw, r_elbow,
                     r_wrist_prosup, r_wrist_pitch, r_wrist_yaw]
    initial_positions: [-0.5, 0.5, 0.0, 0.8, 0.0, 0.0, 0.0]
    joints: [r_shoulder_pitch, r_shoulder_roll, r_shoulder_yaw, r_elbow,
             r_wrist_prosup, r_wrist_pitch, r_wrist_yaw]
    urdf_path: ""
    ee_frame: r_hand
    base_frame: root_link
