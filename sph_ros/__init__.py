"""sph_ros: water in a tank simulated with SPH, as a ROS 2 node and a plain library."""
