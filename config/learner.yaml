# Parameters of the learner (stable_ds_learner, in any namespace); the one-shot CLI has the same
# defaults:
#   stable-ds-learn --bag bags/icub_kinesthetic --out model.npz [--params-file config/learner.yaml]
#   ros2 run stable_ds_ros learner --ros-args --params-file config/learner.yaml
# Topic names are relative: the node resolves them in its namespace (in /r1: /r1/joint_states);
# the one-shot CLI looks them up under / in a bag (/joint_states, /demonstration).
/**/stable_ds_learner:
  ros__parameters:
    bags: [""]                    # learn from these at start ("": none); one-shot: --bag
    topic: joint_states           # demonstration topic
    source: joint_states          # joint_states (hand through ArmKinematics) | pose | point
    marker_topic: demonstration   # std_msgs/String "start" / "stop" around each demonstration
    split: auto                   # auto | markers | rests | none
    max_pause: 0.0                # [s] longest pause inside a demonstration; 0: from the rests
    candidate: elm                # quadratic (L_q) | matrix (L_P) | elm (L_ELM)
    seed: 0
    out: model.npz                # written atomically
    min_samples: 50               # shorter demonstrations are dropped
    min_demonstrations: 1
    max_end_spread: 0.02          # [m] end points further apart do not share a target
    tune: false                   # choose hyperparameters and draws by validation (slow)
    certify: true                 # ex-post certificate before writing
    allow_uncertified: false      # write a model whose certificate is not proven
    certify_seconds: 120.0        # budget of each certificate [s]
    repair_rounds: 3              # refits with the counterexamples while refuted
    model_topic: ~/model          # std_msgs/String, transient local: path of each new model
    status_topic: ~/status        # std_msgs/String JSON
    controller_node: stable_ds_controller    # gets model_path set after learning; "" disables
    record_dir: ""                # bags of the live recordings; "": a temporary folder
    max_record_seconds: 600.0
    # LearnerConfig (names from the paper); eps_RR = 1e-5 as in the paper's iCub experiment
    n_hidden: 100                 # R
    n_candidates: 100000          # N_C
    max_iterations: 2000
    points_per_iteration: 1
    lyapunov_n_hidden: 100
    ridge: 1.0e-5                 # eps_RR of the DS network
    lyapunov_ridge: 1.0e-5        # eps_RR of L_ELM
    satisfaction: 0.99999         # p: no violation among 1e5 fresh candidates
    weight_range: 3.0             # inputs are normalised to the unit box of Omega
    bias_range: 3.0
    lyapunov_input_range: 3.0     # L_ELM input weights and biases; 6-10 lowers M on hard shapes
    alpha: 0.1                    # smallest eigenvalue of P (L_P)
    # The robot (shared table, stable_ds_ros/robot_params.py; docs/robot.md). None of the three
    # URDF sources given: the bundled iCub's right arm (r_hand in root_link).
    robot_description: ""         # URDF XML (as robot_state_publisher's robot_description)
    robot_description_topic: ""   # e.g. robot_description (reliable, transient local)
    urdf_path: ""                 # URDF file
    joints: [""]                  # chain in command order; [""]: iCub arm / base_frame..ee_frame
    ee_frame: ""                  # hand frame; "": r_hand (another robot must name it)
    base_frame: ""                # task-space frame; "": root_link / the URDF's root link
