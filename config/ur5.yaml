# The UR5 of example-robot-data for every node of stable_ds_ros (the robot table,
# stable_ds_ros/robot_params.py; docs/robot.md). Load it after the node's own file, e.g.
#   ros2 run stable_ds_ros controller --ros-args --params-file config/controller.yaml \
#     --params-file config/ur5.yaml
#   stable-ds-demo --robot ur5
# Everything else follows the URDF: the rest posture (mid-range of the limits), the joint speed
# limits (joint_velocity_scale of the URDF's), the simulated arm's PD gains (its inertia).
# On a real ur5, set robot_description_topic: robot_description (and urdf_path: "") to read
# the URDF robot_state_publisher publishes.
/**/stable_ds_controller:
  ros__parameters:
    urdf_path: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint,
             wrist_2_joint, wrist_3_joint]
    ee_frame: tool0
    base_frame: base_link
/**/stable_ds_sim_arm:
  ros__parameters:
    urdf_path: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint,
             wrist_2_joint, wrist_3_joint]
    ee_frame: tool0
    base_frame: base_link
/**/stable_ds_learner:
  ros__parameters:
    urdf_path: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint,
             wrist_2_joint, wrist_3_joint]
    ee_frame: tool0
    base_frame: base_link
