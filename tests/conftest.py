"""Shared test helpers. The core is imported without any ROS runtime."""

from __future__ import annotations

import os

# Any ROS process a test starts stays on loopback with its own domain.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
