# Copyright 2026 The wrist_fes authors  # noqa: A005 (wrist_fes.nodes.operator)
# SPDX-License-Identifier: Apache-2.0
"""
The operator's console as a node: arm, stop, command references, watch the angle.

The main job (``wrist-fes demo``) and the safety tools drive the graph through
this node, spun in a background thread of their own process. It never
publishes ``stim/pulse_width``.
"""

from collections import deque
from collections.abc import Callable
import threading
import time

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.client import Client
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool, Trigger

from wrist_fes.link.backend import NO_WRITER
from wrist_fes.nodes import conversions, topics


ANGLE_BUFFER = 6000  # the last 60 s of wrist/angle at 100 Hz


class Operator(Node):
    """Service clients for the bridge, the reference publisher and angle monitor."""

    def __init__(self, name: str = 'wrist_fes_operator') -> None:
        super().__init__(name)
        self._profile_calls: dict[str, Client] = {
            'start': self.create_client(Trigger, topics.PROFILE_START.name),
            'pause': self.create_client(Trigger, topics.PROFILE_PAUSE.name),
            'stop': self.create_client(Trigger, topics.PROFILE_STOP.name)}
        self._profile_params: Client = self.create_client(SetParameters,
                                                          'reference_profile/set_parameters')
        self.profile_state: float | None = None
        self.profile_elapsed_s = 0.0
        topics.subscription(self, topics.PROFILE_PROGRESS, self._on_progress)
        self._arm: Client = self.create_client(SetBool, 'stim/arm')
        self._stop: Client = self.create_client(Trigger, 'stim/stop')
        self._calibrate: Client = self.create_client(Trigger, 'angle_filter/calibrate')
        self._reference = self.create_publisher(Float64, 'wrist/reference', 10)
        self.angle_deg: float | None = None
        self.angle_time: float | None = None
        self.angle_count = 0
        self.samples: deque[tuple[float, float]] = deque(maxlen=ANGLE_BUFFER)
        self.armed: bool | None = None
        self.create_subscription(Float64, 'wrist/angle', self._on_angle, qos_profile_sensor_data)
        self.create_subscription(Bool, 'stim/armed', self._on_armed, 10)

    def _on_angle(self, msg: Float64) -> None:
        self.angle_deg = msg.data
        self.angle_time = time.monotonic()
        self.angle_count += 1
        self.samples.append((self.angle_time, float(msg.data)))

    def angles_since(self, t_monotonic: float) -> list[tuple[float, float]]:
        """Return the (monotonic time s, angle deg) samples received after ``t_monotonic``."""
        return [(t, a) for t, a in list(self.samples) if t > t_monotonic]

    def writers(self) -> int:
        """Return how many publishers ``stim/pulse_width`` has now."""
        return self.count_publishers('stim/pulse_width')

    def _on_armed(self, msg: Bool) -> None:
        self.armed = bool(msg.data)

    def _on_progress(self, msg) -> None:
        if msg.data:
            self.profile_state = float(msg.data[0])
            self.profile_elapsed_s = float(msg.data[1]) if len(msg.data) > 1 else 0.0

    def set_profile(self, text: str, timeout_s: float = 5.0) -> tuple[bool, str]:
        """Set the reference_profile node's ``profile`` (JSON); return (accepted, reason)."""
        client = self._profile_params
        if not client.wait_for_service(timeout_sec=timeout_s):
            return False, f'service {client.srv_name} not available'
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=text)
        future = client.call_async(SetParameters.Request(
            parameters=[Parameter(name='profile', value=value)]))
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout_s):
            return False, f'service {client.srv_name} did not answer within {timeout_s} s'
        answer = future.result()
        if answer is None:
            return False, f'service {client.srv_name} gave no answer'
        result = answer.results[0]
        return bool(result.successful), str(result.reason)

    def profile(self, action: str, timeout_s: float = 3.0) -> tuple[bool, str]:
        """Call reference_profile/start, /pause or /stop."""
        return self._call(self._profile_calls[action], Trigger.Request(), timeout_s)

    def wait_for_bridge(self, timeout_s: float) -> bool:
        """Wait until stim/arm and stim/stop are served."""
        return (self._arm.wait_for_service(timeout_sec=timeout_s)
                and self._stop.wait_for_service(timeout_sec=timeout_s))

    def wait_for_angle(self, timeout_s: float) -> bool:
        """Wait until a wrist angle has arrived."""
        deadline = time.monotonic() + timeout_s
        while self.angle_count == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        return self.angle_count > 0

    def _call(self, client, request, timeout_s: float) -> tuple[bool, str]:
        if not client.wait_for_service(timeout_sec=timeout_s):
            return False, f'service {client.srv_name} not available'
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout_s):
            return False, f'service {client.srv_name} did not answer within {timeout_s} s'
        result = future.result()
        return bool(result.success), str(result.message)

    def arm(self, on: bool, timeout_s: float = 3.0) -> tuple[bool, str]:
        """Call stim/arm."""
        return self._call(self._arm, SetBool.Request(data=on), timeout_s)

    def arm_when_connected(self, timeout_s: float = 10.0,
                           before: Callable[[], None] | None = None,
                           retry_s: float = 0.1) -> tuple[bool, str]:
        """
        Arm; while the bridge refuses for want of a live writer, retry until ``timeout_s``.

        A controller started a moment ago may not be matched to the bridge yet (DDS
        discovery takes up to a few s): the bridge then refuses to arm (``NO_WRITER``).
        Any other refusal is returned at once. ``before`` runs before each try (a
        test writer publishes its 0 us there).
        """
        deadline = time.monotonic() + timeout_s
        while True:
            if before is not None:
                before()
            ok, text = self.arm(True)
            if ok or not text.startswith(NO_WRITER) or time.monotonic() >= deadline:
                return ok, text
            time.sleep(retry_s)

    def stop(self, timeout_s: float = 3.0) -> tuple[bool, str]:
        """Call stim/stop."""
        return self._call(self._stop, Trigger.Request(), timeout_s)

    def calibrate_angle(self, timeout_s: float = 5.0) -> tuple[bool, str]:
        """Call angle_filter/calibrate (the wrist must be at rest); return (success, message)."""
        return self._call(self._calibrate, Trigger.Request(), timeout_s)

    def node_on_topics(self, name: str, publishes: str, subscribes: str) -> bool:
        """Return True once node ``name`` is seen publishing one topic and subscribing another."""
        pubs = self.get_publishers_info_by_topic(publishes)
        subs = self.get_subscriptions_info_by_topic(subscribes)
        return (any(info.node_name == name for info in pubs)
                and any(info.node_name == name for info in subs))

    def reference(self, angle_deg: float, timeout_s: float = 2.0) -> bool:
        """
        Publish the angle to hold (deg) on wrist/reference, once, so that it arrives.

        Waits (at most ``timeout_s``) until a controller's subscription is matched, then
        until the message is acknowledged (the topic is reliable and volatile: a message
        published before the match, or dropped with its publisher, would be lost, and
        nothing replays it). Returns True once acknowledged.
        """
        deadline = time.monotonic() + timeout_s
        while self._reference.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        self._reference.publish(conversions.float64_msg(angle_deg))
        left = max(deadline - time.monotonic(), 0.1)
        return bool(self._reference.wait_for_all_acked(Duration(seconds=left)))


class OperatorThread:
    """Run an :class:`Operator` in a background executor thread."""

    def __init__(self, name: str = 'wrist_fes_operator') -> None:
        self._owns_context = not rclpy.ok()
        if self._owns_context:
            rclpy.init()
        self.node = Operator(name)
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self._executor.spin()
        except Exception:  # the executor ends when the context shuts down
            pass

    def close(self) -> None:
        """Stop spinning and destroy the node."""
        self._executor.shutdown(timeout_sec=1.0)
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
        if self._owns_context:
            rclpy.try_shutdown()


def main(args=None) -> int:
    """Print the operator's view once (a node module must have a main)."""
    rclpy.init(args=args)
    node = None
    try:
        node = Operator()
        rclpy.spin_once(node, timeout_sec=1.0)
        node.get_logger().info(f'angle {node.angle_deg}, armed {node.armed}')
    except KeyboardInterrupt:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
