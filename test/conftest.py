"""Shared fixtures. Solver tests need no ROS; node tests set their own ROS_DOMAIN_ID."""
import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
