# Defaults of the tank node (ros2 run sph_ros tank --ros-args --params-file config/tank.yaml).
# Fluid parameters (viscosity, surface_tension, stiffness, ...) default to the scene's values.
/tank:
  ros__parameters:
    scene: dam_break_3d_water  # name in config/scenes or a path to a scene YAML (read-only); the thesis model: dam_break_3d
    rate_hz: 60.0              # Hz: one period of simulated time per tick
    frame_id: tank             # tank frame: metres, z up (REP-103)
    parent_frame: world        # static transform parent_frame -> tank on /tf_static (needs tf2_ros); "" = none
    point_fields: [speed]      # optional fields besides x y z: density, pressure, speed, velocity, id (uint32)
    qos: reliable              # or best_effort
    command_timeout: 0.5       # s a push, vortex or IMU reading holds (then the scene's gravity again)
    imu_position: [0.0, 0.0, 0.0]  # m: where the IMU of ~/imu sits in the tank frame (axes as the tank's)
    surface_rate_hz: 10.0      # Hz of the ~/surface mesh (splashsurf); 0 = off; 3D scenes
    vortex_radius: 0.1         # m
    vortex_strength: 8.0       # m/s², peak tangential acceleration
    droplet_radius: 0.04       # m
    max_particles: 0           # 0 = the scene's max_particles
    # pressure_solver defaults to the scene's (wcsph | pcisph | dfsph); settable while running
    mcap_path: ""              # .mcap to record (rosbag2-compatible); empty = off
    mcap_compression: zstd     # zstd, lz4 or none
    mcap_decimation: 1         # record every k-th cloud (and mesh)
    rerun: "off"               # off, a path ending in .rrd, serve, or a viewer address
    rerun_decimation: 2        # log every k-th cloud (and mesh) to Rerun
    rerun_colour_field: speed  # speed, density or pressure
    rerun_segment_s: 600.0     # wall s per .rrd segment (tank.rrd, tank.001.rrd, ...); 0 = one file
