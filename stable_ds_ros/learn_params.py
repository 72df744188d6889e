"""The learner's parameter table: every option of a learning job, declared once.

One :class:`Param` per option (name, default, description, range, choices, read-only). The
learner node declares its ROS parameters from :data:`LEARNER_PARAMS`, the one-shot CLI
(``stable-ds-learn --bag``) builds its flags from it, :class:`stable_ds_ros.learn_job.LearnOptions`
takes its defaults from it and ``config/learner.yaml`` is checked against it by a test. The
robot's rows (URDF, chain, frames) are the shared :data:`stable_ds_ros.robot_params.ROBOT_PARAMS`.

Topic names are relative (``joint_states``, ``demonstration``) or private (``~/model``): the
live node resolves them in its namespace, so it runs in ``/r1`` as it does in ``/``. The
one-shot reader resolves a relative name against ``/`` (:func:`bag_topic`), where a bag recorded
without a namespace has it (``/joint_states``, ``/demonstration``): one table, both uses.

Ranges of :class:`~stable_ds_ros.learning.LearnerConfig` fields are the ones its
``__post_init__`` accepts (closed here; where LearnerConfig excludes an end point, e.g.
``ridge > 0`` or ``satisfaction < 1``, LearnerConfig refuses it with a message naming the field).
No node code: the node, the CLI and :mod:`stable_ds_ros.learn_job` import it.
"""
from __future__ import annotations

from pathlib import Path

from .demos.samples import SOURCE_TYPES
from .demos.segments import SPLITS
from .learning import LearnerConfig
from .learning.lyapunov import CANDIDATES
from .param_table import Param
from .robot_params import ROBOT_PARAMS

#: eps_RR of the paper's iCub experiment (Sec. V) for both networks.
ICUB_CONFIG = LearnerConfig(ridge=1e-5, lyapunov_ridge=1e-5)

#: What the demonstration topic of a node can carry (one message type each).
SOURCES = tuple(name for name in SOURCE_TYPES if name != "auto")


def _config(name: str, description: str, low, high) -> Param:
    return Param(name, getattr(ICUB_CONFIG, name), description, range=(low, high), config=True)


LEARNER_PARAMS: tuple[Param, ...] = (
    Param("bags", [""], "bag folders/files to learn from at start ([''] or []: none; one-shot: "
          "--bag)", read_only=True, one_shot=False),
    Param("topic", "joint_states", "demonstration topic (sensor_msgs/JointState, "
          "geometry_msgs/PoseStamped or PointStamped, see source); relative: in the node's "
          "namespace, in a bag: under /", read_only=True),
    Param("source", "joint_states", "what topic carries: joint_states (hand position through "
          "the arm kinematics), pose or point", choices=SOURCES, read_only=True),
    Param("marker_topic", "demonstration", "std_msgs/String start/stop markers around each "
          "demonstration; relative: in the node's namespace, in a bag: under /",
          read_only=True),
    Param("split", "auto", "how a bag is cut into demonstrations: auto, markers, rests or none",
          choices=SPLITS),
    Param("max_pause", 0.0, "longest stop [s] inside a demonstration of a session cut without "
          "markers (a longer one is a pause only when the movement before it began at a start); "
          "0: estimated per session from its rests", range=(0.0, 3600.0)),
    Param("candidate", "elm", "Lyapunov candidate: quadratic (L_q), matrix (L_P) or elm (L_ELM)",
          choices=tuple(CANDIDATES)),
    Param("seed", 0, "seed of the random networks and the constraint sampling",
          range=(0, 2 ** 31 - 1)),
    Param("out", "model.npz", "model file (.npz), written atomically"),
    Param("min_samples", 50, "demonstrations with fewer samples are dropped",
          range=(2, 1_000_000)),
    Param("min_demonstrations", 1, "fewer demonstrations than this is an error",
          range=(1, 1000)),
    Param("max_end_spread", 0.02, "largest distance between two demonstration end points [m]",
          range=(1e-6, 10.0)),
    Param("tune", False, "choose the hyperparameters and the random draws from the "
          "demonstrations (leave-one-demonstration-out validation, learning.tune; needs >= 2 "
          "demonstrations, tens of fits) instead of fitting the configured ones once"),
    Param("certify", True, "prove stability on Omega ex post before writing the model"),
    Param("allow_uncertified", False, "write the model even if the certificate is not proven"),
    Param("certify_seconds", 120.0, "time budget of each certificate [s]",
          range=(1.0, 3600.0)),
    Param("repair_rounds", 3, "refits with the certificate's counterexamples as constraints "
          "while it is refuted", range=(0, 100)),
    Param("model_topic", "~/model", "std_msgs/String (transient local) announcing each new "
          "model path", read_only=True, one_shot=False),
    Param("status_topic", "~/status", "std_msgs/String with a JSON status", read_only=True,
          one_shot=False),
    Param("controller_node", "stable_ds_controller", "controller whose model_path is set after "
          "learning (relative: in the learner's namespace); empty: only announce",
          one_shot=False),
    Param("record_dir", "", "folder for the recorded bags of the live mode; empty: a temporary "
          "folder", read_only=True, one_shot=False),
    Param("max_record_seconds", 600.0, "longest demonstration recorded [s]; longer ones are cut",
          range=(1.0, 36000.0), one_shot=False),
    _config("n_hidden", "R: hidden neurons of the DS network", 1, 100_000),
    _config("n_candidates", "N_C: candidate samples per iteration", 1, 10_000_000),
    _config("max_iterations", "iterations of each sampling loop before it gives up",
            0, 1_000_000),
    _config("points_per_iteration", "violating samples added per iteration", 1, 10_000),
    _config("lyapunov_n_hidden", "R of the L_ELM network", 1, 100_000),
    _config("ridge", "eps_RR of the DS network (paper, iCub: 1e-5); > 0", 0.0, 1e6),
    _config("lyapunov_ridge", "eps_RR of the L_ELM network (paper, iCub: 1e-5); > 0", 0.0, 1e6),
    _config("satisfaction", "p: fraction of fresh candidates that must satisfy the constraints; "
            "in (0, 1)", 0.0, 1.0),
    _config("weight_range", "input weights uniform in [-range, range] (inputs in the unit box); "
            "> 0", 0.0, 1e6),
    _config("bias_range", "biases uniform in [-range, range]", 0.0, 1e6),
    _config("lyapunov_input_range", "L_ELM input weights and biases uniform in [-range, range]; "
            "6-10 lowers M where demonstrations move away from x*; > 0", 0.0, 1e6),
    _config("alpha", "smallest eigenvalue of P for L_P; in (0, 1]", 0.0, 1.0),
    *ROBOT_PARAMS,
)

#: ``{name: Param}`` of :data:`LEARNER_PARAMS`.
PARAMS: dict[str, Param] = {p.name: p for p in LEARNER_PARAMS}

#: ``{name: default}``: what ``config/learner.yaml`` holds.
DEFAULTS: dict = {p.name: p.default for p in LEARNER_PARAMS}

#: Names of the parameters that are LearnerConfig fields.
CONFIG_FIELDS: tuple[str, ...] = tuple(p.name for p in LEARNER_PARAMS if p.config)


def check_choices(values: dict) -> None:
    """Raise ValueError naming the first string parameter whose value is not one of its choices."""
    for param in LEARNER_PARAMS:
        if param.choices is not None and values[param.name] not in param.choices:
            raise ValueError(f"{param.name} must be one of {list(param.choices)}, got "
                             f"{values[param.name]!r}")


def bag_topic(name: str, option: str = "topic") -> str:
    """The name under which topic ``name`` is stored in a bag recorded in the root namespace.

    The live node resolves a relative name (``joint_states``) in its namespace; a bag holds
    fully qualified names, and the one-shot reader resolves a relative one against ``/``
    (``joint_states`` -> ``/joint_states``), so the table's relative defaults read the bags
    recorded without a namespace. A bag recorded in ``/r1`` is read with ``--topic
    /r1/joint_states``. A private name (``~/...``) has no meaning in a bag: ValueError.
    """
    text = str(name).strip()
    if not text or text.startswith("~") or "//" in text or text.endswith("/"):
        raise ValueError(f"{option} must be a topic name such as joint_states or /r1/joint_states"
                         f" (not empty, private or ending in /), got {name!r}")
    return text if text.startswith("/") else "/" + text


def check_out(out) -> Path:
    """The model file ``out`` (user folder expanded); raise ValueError unless it ends in .npz."""
    path = Path(str(out)).expanduser()
    if path.suffix != ".npz":
        raise ValueError(f"out must end with .npz, got {str(out)!r}")
    return path



def read_params_file(path: str | Path, node: str = "stable_ds_learner") -> dict:
    """The learner's ``ros__parameters`` of a ROS 2 parameter YAML file (``--params-file``).

    Sections keyed ``/**``, ``/**/NODE`` (as ``config/learner.yaml``), ``NODE`` or ``/NODE``
    apply, in that order (later ones win); ``node`` is the learner node's name.

    Raises
    ------
    ValueError
        The file cannot be read or parsed, or it sets parameters the table does not have.
    """
    import yaml  # only with --params-file

    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"--params-file {str(path)!r}: {exc}") from exc
    values = {}
    name = node
    for key in ("/**", "/**/" + name, name, "/" + name):
        section = (data or {}).get(key) if isinstance(data, dict) else None
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            values.update(section["ros__parameters"])
    unknown = sorted(set(values) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"--params-file {str(path)!r}: unknown parameters {unknown}")
    return values

__all__ = ["CONFIG_FIELDS", "DEFAULTS", "ICUB_CONFIG", "LEARNER_PARAMS", "PARAMS", "Param",
           "SOURCES", "bag_topic", "check_choices", "check_out", "read_params_file"]
