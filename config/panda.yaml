# The Franka Emika Panda of example-robot-data for every node of stable_ds_ros (the robot table,
# stable_ds_ros/robot_params.py; docs/robot.md). Load it after the node's own file, e.g.
#   ros2 run stable_ds_ros controller --ros-args --params-file config/controller.yaml \
#     --params-file config/panda.yaml
#   stable-ds-demo --robot panda
# Everything else follows the URDF: the rest posture (mid-range of the limits), the joint speed
# limits (joint_velocity_scale of the URDF's), the simulated arm's PD gains (its inertia).
# On a real panda, set robot_description_topic: robot_description (and urdf_path: "") to read
# the URDF robot_state_publisher publishes.
/**/stable_ds_controller:
  ros__parameters:
    urdf_path: package://example-robot-data/robots/panda_description/urdf/panda.urdf
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
             panda_joint6, panda_joint7]
    ee_frame: panda_hand_tcp
    base_frame: panda_link0
/**/stable_ds_sim_arm:
  ros__parameters:
    urdf_path: package://example-robot-data/robots/panda_description/urdf/panda.urdf
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
             panda_joint6, panda_joint7]
    ee_frame: panda_hand_tcp
    base_frame: panda_link0
/**/stable_ds_learner:
  ros__parameters:
    urdf_path: package://example-robot-data/robots/panda_description/urdf/panda.urdf
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
             panda_joint6, panda_joint7]
    ee_frame: panda_hand_tcp
    base_frame: panda_link0
