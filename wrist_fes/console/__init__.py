# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The operator console: a web page served on localhost to watch, arm, command and stop.

Pure parts (no rclpy): the WebSocket codec (:mod:`.websocket`), the token and
Origin checks (:mod:`.access`), the state model and its policies, time injected
(:mod:`.session`); the HTTP/WebSocket server on the standard library
(:mod:`.server`) and the page's assets (``static/``). ``wrist_fes.nodes.console``
wires them to the graph.
"""
