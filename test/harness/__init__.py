# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The one harness for process tests and benchmarks: graphs of node processes on a device.

Importable as ``harness`` by the tests (``pythonpath = test`` in setup.cfg) and by
the scripts in ``benchmarks/`` (they put ``test/`` on ``sys.path``). It is test
code, never installed: the product's own orchestrator, :mod:`wrist_fes.cli.graph`
(the demo runs on it), is what starts and stops the processes here too.

* :mod:`harness.waiting`: :func:`wait_until` and :class:`NotReady`;
* :mod:`harness.processes`: the isolated ROS environment and :class:`Procs`;
* :mod:`harness.events`: the device's event log read as it grows
  (:class:`EventTail`) and the device clock seen from the host (:class:`DeviceClock`);
* :mod:`harness.devices`: how to start each kind of device and the bridge for it;
* :mod:`harness.scripts`: child-process scripts (a stop terminal, a bag replay);
* :mod:`harness.rig`: :class:`GraphRig`, the virtual device with stim_bridge,
  angle_filter, wiener_pid as processes and an operator node in this process.
"""
