"""mmtla_control: multiple-model two-level adaptive control (MMTLA) for ROS 2."""

__version__ = "0.1.0"
