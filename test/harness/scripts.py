# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Child-process scripts (run as ``python -c SCRIPT TRIGGER``): other terminals of a fault.

Each is started, and its rclpy loaded, before the fault is timed, so that its start-up
does not load the CPU at the moment measured; it prints ``ready`` and acts once the
trigger file given as ``argv[1]`` appears, printing the host time (CLOCK_MONOTONIC, s)
at which it acted.
"""

# Calls stim/stop from a terminal of its own.
STOP_SCRIPT = """
import os, sys, time
import rclpy
from std_srvs.srv import Trigger
rclpy.init()
node = rclpy.create_node('harness_stop_terminal')
client = node.create_client(Trigger, 'stim/stop')
if not client.wait_for_service(timeout_sec=30.0):
    print('stim/stop not available', flush=True)
    sys.exit(1)
print('ready', flush=True)
while not os.path.exists(sys.argv[1]):
    time.sleep(0.002)
print(f'calling stim/stop at {time.monotonic():.6f}', flush=True)
future = client.call_async(Trigger.Request())
rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
result = future.result()
print(f'answer success={result.success} message={result.message}', flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""

# Like `ros2 bag play` of a recorded session: another process that starts publishing
# stim/pulse_width (345 us, above the subject limit) at 50 Hz.
REPLAY_SCRIPT = """
import os, sys, time
import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node('harness_bag_replay')
print('ready', flush=True)
while not os.path.exists(sys.argv[1]):
    time.sleep(0.002)
pub = node.create_publisher(Float64, 'stim/pulse_width', 10)
print(f'publisher created at {time.monotonic():.6f}', flush=True)
node.create_timer(0.02, lambda: pub.publish(Float64(data=345.0)))
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
    print('replay ended', flush=True)
"""
