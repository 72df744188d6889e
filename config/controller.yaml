# Parameters of the controller node (stable_ds_controller), in any namespace; load with
#   ros2 run stable_ds_ros controller --ros-args --params-file config/controller.yaml [-r __ns:=/r1]
# Topics (relative: they follow the namespace; rename with remapping, e.g.
# -r joint_states:=/robot/joint_states): joint_states in, stable_ds_learner/model in,
# ~/goal (geometry_msgs/PointStamped) in; ~/joint_command, ~/velocity_command, ~/status,
# ~/markers, forward_command_topic out; ~/enable (std_srvs/SetBool); /diagnostics.
/**/stable_ds_controller:
  ros__parameters:
    model_path: ""                # StableDS .npz (metres, base frame); set at run time to reload
    model_topic: stable_ds_learner/model   # announced model paths (transient local); "" disables
    max_model_bytes: 16777216     # larger model files are refused before they are opened
    max_model_shift: 0.1          # while enabled, a new model's x* must be this close to the goal [m]
    autostart: false              # true: command as soon as model + joint state; false: ~/enable
    enable_ramp: 0.2              # commands ramp in over this after enabling / a model swap [s]
    verify_certificate: true      # check the model's witness (no witness: prove again) on loading
    certificate_max_seconds: 10.0 # budget of that proof [s]
    allow_uncertified: false      # true: use a model that is not proven (status says so)
    rate: 100.0                   # control loop [Hz]
    # The robot (shared table, stable_ds_ros/robot_params.py; docs/robot.md). None of the three
    # URDF sources given: the bundled iCub's right arm (r_hand in root_link).
    robot_description: ""         # URDF XML (as robot_state_publisher's robot_description)
    robot_description_topic: ""   # e.g. robot_description (reliable, transient local); waits
    urdf_path: ""                 # URDF file
    joints: [""]                  # chain in command order; [""]: iCub arm / base_frame..ee_frame
    ee_frame: ""                  # hand frame; "": r_hand (another robot must name it)
    base_frame: ""                # task-space frame; "": root_link / the URDF's root link
    rest_positions: [-0.5, 0.5, 0.0, 0.8, 0.0, 0.0, 0.0]   # null-space posture [rad] (the
                                  # iCub's home; unchanged on another chain: mid-range)
    null_space_gain: 0.5
    joint_velocity_limit: 1.0     # [rad/s] iCub (its URDF's are placeholders), unstated joints
    joint_velocity_scale: 0.5     # other arms: this fraction of the URDF's speed limits
    max_speed: 0.15               # hand speed clamp [m/s]
    max_goal_shift: 0.1           # ~/goal farther than this from the learned x* is refused [m]
    outside_speed: 0.03           # straight-line approach speed outside Omega [m/s]
    goal_tolerance: 0.005         # CONVERGED within [m]
    state_timeout: 0.1            # older joint states halt the arm [s] (node and steady clock)
    max_tracking_error: 0.05      # re-anchor the joint reference beyond this drift [rad]
    hold_orientation: false
    realtime_priority: 0          # SCHED_FIFO priority of the loop (needs CAP_SYS_NICE); 0: default scheduler
    status_rate: 10.0             # [Hz]; state changes are published at once
    marker_rate: 2.0              # [Hz]
    prediction_horizon: 3.0       # [s]
    prediction_dt: 0.05           # [s]
    forward_command_topic: forward_position_controller/commands   # "" disables
    trajectory_topic: ""          # e.g. joint_trajectory_controller/joint_trajectory
    trajectory_time_from_start: 0.05
