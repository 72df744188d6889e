"""Where a node's robot comes from: its robot parameters, or the ``robot_description`` topic.

:class:`RobotSource` reads the robot rows of a node's parameters
(:data:`stable_ds_ros.robot_params.ROBOT_PARAMS`). With ``robot_description_topic`` empty the
robot is ready at once; otherwise the node subscribes to that topic (``std_msgs/String``,
reliable and transient local, as ``robot_state_publisher`` publishes it) and waits: until the
first URDF arrives the diagnostics say so (WARN, naming the topic), and a URDF that does not
give the chain is reported there and waited past. The topic, when set, takes the place of a
``robot_description`` or ``urdf_path`` also given (a warning says so).
"""
from __future__ import annotations

from collections.abc import Callable

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from ..robot.description import RobotDescription
from .diagnostics import WARN, Diagnostics, Report

#: What robot_state_publisher offers on robot_description.
DESCRIPTION_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)


class RobotSource:
    """The robot of ``node``; calls ``on_ready(description)`` once it is known.

    Parameters
    ----------
    node : rclpy.node.Node
    values : mapping
        The node's parameter values (the robot rows are read).
    on_ready : callable (RobotDescription) -> None
        Builds whatever needs the robot; called at once when no topic is set, else from the
        subscription callback. An exception it raises (ValueError, TypeError,
        FileNotFoundError) is logged and shown, and the next URDF on the topic is tried.
    """

    def __init__(self, node, values, on_ready: Callable[[RobotDescription], None]) -> None:
        self.node = node
        self.description = RobotDescription.from_values(values)
        self.topic = str(values.get("robot_description_topic", "") or "")
        self._on_ready = on_ready
        self.error = ""
        self.ready = False
        self.subscription = None
        self._diagnostics = None
        if not self.topic:
            self.ready = True
            on_ready(self.description)
            return
        if self.description.given:  # the topic was asked for by name: it wins
            node.get_logger().warning(f"robot_description_topic {self.topic!r} set: the URDF of "
                                      f"robot_description / urdf_path is not used")
        self.subscription = node.create_subscription(String, self.topic, self._on_message,
                                                     DESCRIPTION_QOS)
        self._diagnostics = Diagnostics(node, self._report)
        node.get_logger().info(f"waiting for the URDF on {self.topic_name}")

    @property
    def topic_name(self) -> str:
        """The resolved topic name ("" when off)."""
        return self.subscription.topic_name if self.subscription is not None else ""

    def _report(self) -> Report:
        why = f"; last URDF refused: {self.error}" if self.error else ""
        return Report(WARN, f"waiting for robot_description on {self.topic_name}{why}",
                      {"state": "WAITING_FOR_ROBOT_DESCRIPTION",
                       "robot_description_topic": self.topic_name, "error": self.error})

    def _on_message(self, msg: String) -> None:
        if self.ready:
            return  # the robot is built; a later URDF would need a restart
        description = self.description.with_xml(msg.data)
        try:
            self._on_ready(description)
        except (ValueError, TypeError, FileNotFoundError) as exc:
            self.error = " ".join(str(exc).split())
            self.node.get_logger().error(f"URDF on {self.topic_name} refused: {self.error}")
            self._diagnostics.update()
            return
        self.ready = True
        self.description = description
        self.error = ""
        self.node.destroy_timer(self._diagnostics.timer)
        self.node.destroy_publisher(self._diagnostics.publisher)
        self._diagnostics = None
        self.node.get_logger().info(f"URDF received on {self.topic_name} "
                                    f"({len(msg.data)} characters)")


__all__ = ["DESCRIPTION_QOS", "RobotSource"]
