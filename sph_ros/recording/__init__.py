"""Recording and replay: rosbag2-compatible MCAP, Rerun, replay and recovery."""
