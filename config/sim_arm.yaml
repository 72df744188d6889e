# Parameters of the simulated arm (stable_ds_sim_arm), in any namespace; load with
#   ros2 run stable_ds_ros sim_arm --ros-args --params-file config/sim_arm.yaml [-r __ns:=/r1]
# Topics (relative; remap to rename): joint_states out (position, velocity, effort),
# stable_ds_controller/joint_command in, ~/push_force (WrenchStamped), ~/push, ~/joint_offset in;
# /diagnostics. The dynamic model and its defaults: docs/dynamics.md.
/**/stable_ds_sim_arm:
  ros__parameters:
    rate: 100.0                   # simulation and joint_states [Hz]
    dynamics: true                # rigid-body arm (joint PD loop, 1 kHz); false: first-order lag
    # PD gains per joint of `joints` (a single number, e.g. -p joint_stiffness:=0.0, applies to
    # all); these are the right arm's JOINT_DEFAULTS; unchanged, another arm gets its gains
    # from its own inertia and joint_bandwidth.
    joint_stiffness: [100.0, 100.0, 60.0, 60.0, 5.0, 5.0, 5.0]   # K [N m/rad]
    joint_damping: [5.0, 5.0, 2.5, 2.5, 0.2, 0.2, 0.2]          # D [N m s/rad]
    gravity_compensation: true    # motor adds the model's gravity torque g(q)
    wait_for_subscriber: true     # hold the initial state until joint_states has a subscriber
    push_duration: 0.2            # a ~/push_force wrench acts this long [s]
    time_constant: 0.05           # first-order lag [s] (lag model; dynamics: joints off the chain)
    max_velocity: 3.0             # motor speed cap of the lag model [rad/s]
    initial_joints: [r_shoulder_pitch, r_shoulder_roll, r_shoulder_yaw, r_elbow,
                     r_wrist_prosup, r_wrist_pitch, r_wrist_yaw]
    initial_positions: [-0.5, 0.5, 0.0, 0.8, 0.0, 0.0, 0.0]   # (ignored on another robot)
    joint_bandwidth: 40.0         # another arm: K = M_ii w^2, D = 2 M_ii w [rad/s]
    # The robot (shared table, stable_ds_ros/robot_params.py; docs/robot.md). None of the three
    # URDF sources given: the bundled iCub's right arm (r_hand in root_link).
    robot_description: ""         # URDF XML (as robot_state_publisher's robot_description)
    robot_description_topic: ""   # e.g. robot_description (reliable, transient local); waits
    urdf_path: ""                 # URDF file
    joints: [""]                  # chain in command order; [""]: iCub arm / base_frame..ee_frame
    ee_frame: ""                  # hand frame; "": r_hand (another robot must name it)
    base_frame: ""                # task-space frame; "": root_link / the URDF's root link
