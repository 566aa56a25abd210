# The paper's world: a 50 m square and a full-size car. One file for the whole graph;
# each node reads its own section, and every node that models the car reads /**.
/**:
  ros__parameters:
    vehicle.wheelbase: 3.0        # m, rear axle to front axle
    vehicle.length: 4.6           # m, bumper to bumper
    vehicle.width: 1.6            # m
    vehicle.rear_overhang: 0.8    # m, rear bumper to rear axle (base_link)
    vehicle.min_speed: -1.0       # m/s, reverse limit
    vehicle.max_speed: 4.0        # m/s
    vehicle.max_steer: 0.6        # rad, front-wheel steering limit
    vehicle.max_accel: 2.0        # m/s^2, |a| limit (braking too)

ackermann_sim:
  ros__parameters:
    scenario: default             # embedded scenario name or a scenario YAML path
    seed: 0                       # seed of LiDAR noise and dropouts
    odom_rate: 50.0               # Hz, odom and physics catch-up
    catch_up_step: 0.1            # s, most physics time one odom tick advances (after a stall of the sim)
    imu_rate: 50.0                # Hz
    publish_clock: false          # publish /clock from the sim's time
    clock_rate: 100.0             # Hz
    publish_ground_truth_obstacles: false   # publish the scenario's obstacles on `obstacles`
    ground_truth_rate: 10.0       # Hz, obstacles, when publish_ground_truth_obstacles
    publish_goal: true            # publish the scenario's goal on goal_pose (latched, repeated at status_rate)
    circle_sides: 16              # circles are published as circumscribed polygons
    cmd_vel_stamped: true         # cmd_vel is TwistStamped (false: plain Twist)
    odom_frame: odom              # frame of odom, obstacles and the goal
    base_frame: base_link         # child frame of odom: the rear-axle centre
    imu_frame: imu_link           # frame_id of imu/data
    status_rate: 2.0              # Hz, sim/status and diagnostics
    gravity: 9.80665              # m/s^2, IMU z acceleration
    sim.physics_rate: 200.0       # Hz, integration of eq. (25), finer than control
    sim.command_timeout: 0.2      # s without a fresh cmd_vel -> brake to stop (watchdog)
    sim.max_steer_rate: 1.5       # rad/s, steering actuator rate
    sim.speed_tolerance: 0.05     # m/s, commands beyond the speed limits by more are rejected
    sim.standstill_speed: 0.01     # m/s, slower and commanded to stand: the watchdog brakes nothing, counts no stop
    sim.stopped_contact_speed: 0.05  # m/s, a walker touching the car slower than this walked into it: struck_while_stopped
    lidar.beams: 360              # beams per scan
    lidar.fov: 6.283185307179586  # rad, 360 deg
    lidar.range_min: 0.1          # m
    lidar.range_max: 20.0         # m
    lidar.rate: 10.0              # Hz
    lidar.mount_x: 1.5            # m, base_link -> laser
    lidar.mount_y: 0.0            # m, laser position in base_link
    lidar.mount_yaw: 0.0          # rad
    lidar.noise_std: 0.01         # m, Gaussian range noise
    lidar.dropout_prob: 0.0       # probability of a NaN (dropped) beam
    lidar.frame_id: laser         # frame_id of the scans
    # Perturbations (nmpcb_sim.perturbations): all off, the kind car; a profile (config/profiles/) turns them on.
    perturbation.lidar_mount_error_x: 0.0     # m, true LiDAR position minus lidar.mount_x (rays cast from the true one; tf says the nominal)
    perturbation.lidar_mount_error_y: 0.0     # m, true LiDAR position minus lidar.mount_y
    perturbation.lidar_mount_error_yaw: 0.0   # rad, true LiDAR heading minus lidar.mount_yaw
    perturbation.mixed_pixel_prob: 0.0        # probability that the farther beam of a depth edge returns a depth between the two
    perturbation.mixed_pixel_min_jump: 0.3    # m, difference of neighbouring returns that makes a depth edge
    perturbation.odom_scale_error: 0.0        # relative error of odometry distance and speed (0.02: 2 % too much)
    perturbation.odom_yaw_rate_bias: 0.0      # rad/s, added to the yaw rate the odometry integrates and reports
    perturbation.odom_lateral_slip: 0.0       # s, sideways slip speed per m/s^2 of lateral acceleration, unseen by the odometry
    perturbation.speed_time_constant: 0.0     # s, first-order lag of the speed behind the command (within max_accel)
    perturbation.steer_backlash: 0.0          # rad, play between steering servo and wheels
    perturbation.command_latency: 0.0         # s, a command takes effect this long after it reaches the driver
    perturbation.scan_stamp_offset: 0.0       # s, added to every scan stamp against the odometry clock
    perturbation.scan_stamp_jitter: 0.0       # s, standard deviation of each scan stamp's Gaussian error

# LaserScan -> convex obstacle polygons in odom.
scan_to_polygons:
  ros__parameters:
    laser_frame: laser                          # frame_id a scan must carry; other scans are rejected
    odom_frame: odom                            # frame of the published polygons
    mount_x: 1.5                                # m, laser position in base_link
    mount_y: 0.0                                # m, laser position in base_link
    mount_yaw: 0.0                              # rad, laser heading in base_link
    fixed_sensor: false                         # ignore odometry: base_link stays at the odom origin (fixed sensor, bag without odometry)
    odom_buffer_duration: 2.0                   # s of odometry kept to interpolate the pose at a scan stamp
    max_pose_extrapolation: 0.05                # s a scan may be newer than the newest odometry (pose extrapolated); newer scans wait
    odom_queue_depth: 100                       # odometry messages held for the next scan (taken at each scan): at least the odometry rate times the longest time between scans
    odom_wait_period: 0.01                      # s, a scan newer than that looks again this often for the odometry that covers it, until the next scan
    range_noise: 0.06                           # m, width of the band the returns of a flat surface fall in: polygons are this thick and every return lies within it of its polygon (compare the diagnostic range_noise_measured_m: the noise across surfaces the scans show)
    noise_smoothing: 5.0                        # measurements over which the measured noise across surfaces (the diagnostic range_noise_measured_m) is averaged, exponentially
    noise_interval: 10                          # the noise across surfaces (a diagnostic) is measured on one scan in this many
    breakpoint_distance: 0.1                    # m, gap between neighbouring returns that always separates objects, at range 0
    breakpoint_min_incidence: 0.174532925199    # rad, shallowest beam-to-surface angle at which a surface stays one object; the gap threshold grows with range from it
    breakpoint_max_skipped_beams: 2             # most neighbouring beams without a valid return that one object may span (dropouts)
    persistence_time: 5.0                       # s an obstacle is kept after it was last seen (out of view or occluded)
    persistence_radius: 10.0                    # m, remembered obstacles farther than this from the robot are forgotten
    min_remembered_returns: 3                   # an obstacle out of view is remembered only while at least this many of its returns are (lone returns are often mixed pixels at depth edges)
    reobserve_distance: 0.1                     # m, a remembered surface within this of a new return is the same surface (replaced)
    max_polygons: 64                            # most polygons published per scan, nearest to the car's footprint first
    marker_line_width: 0.05                     # m, LINE_STRIP width for RViz
    # Moving obstacles: tracked across scans, velocities on obstacles/tracks, kept out of the memory.
    tracking.enabled: true                      # track obstacles across scans: publish their velocities on obstacles/tracks and keep moving ones out of the memory (off: every obstacle is static, as before tracking)
    tracking.min_returns: 3                     # objects (clusters of returns) with fewer returns are not tracked
    tracking.max_object_size: 1.5               # m, objects (clusters of returns) wider than this are structure: never tracked, always static
    tracking.association_distance: 0.5          # m, farthest a cluster centroid may lie from a track's predicted one and be its next measurement
    tracking.acceleration_noise: 1.0            # m/s^2, standard deviation of the white acceleration of the constant-velocity model
    tracking.measurement_noise: 0.1             # m, standard deviation of a centroid measurement, in each direction
    tracking.spread_noise: 1.0                  # the centroid's standard deviation grows by this times the spread (standard deviation) of its cluster's returns in each direction: partial views shift it
    tracking.initial_speed_noise: 1.5           # m/s, standard deviation of a new track's velocity (it starts at 0)
    tracking.moving_speed: 0.4                  # m/s, a track whose speed, less moving_confidence standard deviations, reaches this is moving
    tracking.static_speed: 0.2                  # m/s, a moving track whose speed, less moving_confidence standard deviations, falls below this is static again
    tracking.moving_confidence: 2.0             # standard deviations of speed subtracted before it is compared
    tracking.track_timeout: 0.5                 # s, a track not seen for this long is dropped
    tracking.footprint_history: 10              # scans of footprints (where its returns lay) a track keeps: once moving, the memory forgets its returns there

# The Neural Dubins planner and the obstacle-unaware Dubins baseline.
neural_dubins_planner:
  ros__parameters:
    rate: 10.0                     # Hz, planning steps per second
    frame_id: odom                 # frame of odom, goal_pose, obstacles and plan
    goal: [.nan, .nan, .nan]       # m, m, rad: [x, y, theta] used until a goal_pose arrives; NaN = none
    odom_jump_tolerance: 1.0       # m, odometry moving farther than the car can drive plus this between two messages is a jump (a reset, a new scenario): the planner starts a new episode
    autostart: true                # configure and activate at start-up (false: wait for a lifecycle manager)
    planner.model_path: ''         # model checkpoint (.pt); a bare name = one shipped in the package ('' = the paper car's)
    planner.reference_speed: 3.0   # m/s, cruise speed of the reference
    planner.goal_decel: 1.0        # m/s^2, deceleration of the reference into the goal
    planner.radius_factor: 1.2     # plans' Dubins turning radius, a multiple of the car's minimum
    planner.path_step: 0.25        # m, arc-length spacing of the published plan
    planner.target_clearance: 0.5  # m, least footprint clearance at a predicted target
    planner.max_detour: 1.5        # a plan longer than this times the straight distance is a loop: rejected
    planner.goal_distance: 0.0     # m, plan to the goal itself within this distance; 0 = the model's lookahead
    planner.goal_tolerance: 1.0    # m, within this distance the goal is reached and the plan holds
    planner.approach_tolerance: 0.5 # m, where the goal needs a loop, a plan along one turn to within this of it instead of backing out to turn (< goal_tolerance; 0: never)
    planner.threads: 1             # torch CPU threads
    planner.torchscript: false     # run the network's encoders (reference path, grid) compiled to TorchScript; the per-step decoder tick runs in numpy either way
    planner.recovery.enabled: true                # detect deadlocks and recover from them (off: the planner alone)
    planner.recovery.progress_window: 8.0         # s, a deadlock: the car came no nearer the goal by progress_distance in this long (a stall or a loop)
    planner.recovery.progress_distance: 1.0       # m, the approach to the goal that counts as progress
    planner.recovery.reverse_distance: 8.0        # m, how far the car backs out of a deadlock, at most: it stops as soon as a route leaves the way it faces
    planner.recovery.reverse_speed: 1.0           # m/s, speed of backing out (at most the car's reverse limit)
    planner.recovery.reverse_clearance: 0.3       # m, the footprint keeps this from obstacles along the way back
    planner.recovery.route_clearance: 0.6         # m, the route's rear axle keeps half the car's width plus this from obstacles where it can
    planner.recovery.route_resolution: 0.5        # m, cell size of the route search
    planner.recovery.route_margin: 10.0           # m, the route search covers the box around car and goal grown by this
    planner.recovery.route_look_spacing: 1.0      # m, backing out, a route is looked for after every this much travel
    planner.recovery.route_turn_margin: 1.2       # the route the car drives turns at this many times the car's tightest radius at most
    planner.recovery.route_join_distance: 20.0    # m, the route is redrawn as Dubins hops of at most this far along it
    planner.recovery.route_detour: 1.5            # a hop after the first is at most this many times the stretch of route it replaces (no loops)
    planner.recovery.route_speed: 2.0             # m/s, cruise speed along the route
    planner.recovery.route_lateral_accel: 1.0     # m/s^2, the speed along the route keeps v^2 times its curvature below this
    planner.recovery.route_deviation: 3.0         # m, a car this far from its route searches it again
    planner.recovery.route_replan_period: 2.0     # s, the route is checked against the obstacles (and, with none, searched again) this often
    planner.recovery.clear_distance: 10.0         # m, the route is followed until the car is this much nearer the goal than where it got stuck
    planner.recovery.route_memory_time: 60.0      # s, the route search also knows, for this long, the obstacles perception has let go (none judged moving); 0 = only what perception holds
    planner.recovery.route_round_blocked_goal: true  # with no usable target of its own and the way to the goal blocked, the planner follows a route round at once

dubins_planner:
  ros__parameters:
    rate: 10.0                     # Hz, planning steps per second
    frame_id: odom                 # frame of odom, goal_pose, obstacles and plan
    goal: [.nan, .nan, .nan]       # m, m, rad: [x, y, theta] used until a goal_pose arrives; NaN = none
    odom_jump_tolerance: 1.0       # m, odometry moving farther than the car can drive plus this between two messages is a jump (a reset, a new scenario): the planner starts a new episode
    autostart: true                # configure and activate at start-up (false: wait for a lifecycle manager)
    planner.model_path: ''         # unused by the obstacle-unaware baseline
    planner.reference_speed: 3.0   # m/s, cruise speed of the reference
    planner.goal_decel: 1.0        # m/s^2, deceleration of the reference into the goal
    planner.radius_factor: 1.2     # Dubins turning radius, a multiple of the car's minimum
    planner.path_step: 0.25        # m, arc-length spacing of the published plan
    planner.target_clearance: 0.5  # unused by the baseline (it has no predicted target)
    planner.max_detour: 1.5        # unused by the baseline
    planner.goal_distance: 0.0     # unused by the baseline (it always plans to the goal)
    planner.goal_tolerance: 1.0    # m, within this distance the goal is reached and the plan holds
    planner.approach_tolerance: 0.5 # unused by the baseline (it drives the loop)
    planner.threads: 1             # unused by the baseline
    planner.torchscript: false     # unused by the baseline
    planner.recovery.enabled: false               # off: the obstacle-unaware baseline stays so
    planner.recovery.progress_window: 8.0         # s, a deadlock: the car came no nearer the goal by progress_distance in this long (a stall or a loop)
    planner.recovery.progress_distance: 1.0       # m, the approach to the goal that counts as progress
    planner.recovery.reverse_distance: 8.0        # m, how far the car backs out of a deadlock, at most: it stops as soon as a route leaves the way it faces
    planner.recovery.reverse_speed: 1.0           # m/s, speed of backing out (at most the car's reverse limit)
    planner.recovery.reverse_clearance: 0.3       # m, the footprint keeps this from obstacles along the way back
    planner.recovery.route_clearance: 0.6         # m, the route's rear axle keeps half the car's width plus this from obstacles where it can
    planner.recovery.route_resolution: 0.5        # m, cell size of the route search
    planner.recovery.route_margin: 10.0           # m, the route search covers the box around car and goal grown by this
    planner.recovery.route_look_spacing: 1.0      # m, backing out, a route is looked for after every this much travel
    planner.recovery.route_turn_margin: 1.2       # the route the car drives turns at this many times the car's tightest radius at most
    planner.recovery.route_join_distance: 20.0    # m, the route is redrawn as Dubins hops of at most this far along it
    planner.recovery.route_detour: 1.5            # a hop after the first is at most this many times the stretch of route it replaces (no loops)
    planner.recovery.route_speed: 2.0             # m/s, cruise speed along the route
    planner.recovery.route_lateral_accel: 1.0     # m/s^2, the speed along the route keeps v^2 times its curvature below this
    planner.recovery.route_deviation: 3.0         # m, a car this far from its route searches it again
    planner.recovery.route_replan_period: 2.0     # s, the route is checked against the obstacles (and, with none, searched again) this often
    planner.recovery.clear_distance: 10.0         # m, the route is followed until the car is this much nearer the goal than where it got stuck
    planner.recovery.route_memory_time: 60.0      # s, the route search also knows, for this long, the obstacles perception has let go (none judged moving); 0 = only what perception holds
    planner.recovery.route_round_blocked_goal: true  # with no usable target of its own and the way to the goal blocked, the planner follows a route round at once

# The RDA planner baseline (Han et al. 2023).
rda_planner:
  ros__parameters:
    plan_rate: 10.0                     # Hz; planning calls (RDA replans every dt)
    odom_timeout: 0.5                   # s; older odometry -> no new plan
    goal: [.nan, .nan, .nan]            # [x, y, theta] in odom; NaN = wait for goal_pose
    odom_frame: odom                    # frame of plan, goal and obstacles
    odom_jump_tolerance: 1.0            # m; odometry moving farther than the car can drive plus this is a jump: the planner starts afresh
    horizon: 10                         # receding horizon, steps
    dt: 0.1                             # step of the model and of the plan [s]
    reference: global                   # reference path: global (an A* plan around the obstacles in view) | dubins (obstacle-unaware Dubins curve to the goal pose)
    global_resolution: 0.75             # cell size of the global A* [m]
    global_inflation: 1.5               # the global path keeps the rear axle this far from obstacles where it can [m]
    global_margin: 8.0                  # the global search covers the box around car and goal grown by this [m]
    global_approach: 15.0               # the global path ends in a turn and a straight into the goal from as far back as this where that is clear [m]
    global_replan_period: 1.0           # the global path is searched again this often, and on a new goal [s]
    cruise_speed: 3.0                   # speed of the reference [m/s]
    goal_decel: 1.0                     # deceleration of the reference to stop at the goal [m/s^2]
    radius_factor: 1.2                  # Dubins turning radius, a multiple of the car minimum
    path_step: 0.25                     # arc-length sampling of the reference [m]
    weight_position: 1.0                # tracking weight on x, y [1/m^2]
    weight_speed: 0.5                   # tracking weight on v [s^2/m^2]
    weight_heading: 0.5                 # tracking weight on theta [1/rad^2]
    weight_terminal: 2.0                # terminal tracking weight, a multiple of the stage weights
    weight_accel: 0.1                   # input weight on a [s^4/m^2]
    weight_steer: 0.1                   # input weight on delta [1/rad^2]
    weight_steer_rate: 1.0              # weight on the change of delta per step [1/rad^2]
    safety_reward: 10.0                 # eta: cost reward per metre of safety distance d_t, per step [1/m]
    min_sd: 0.1                         # least safety distance the plan keeps from obstacles [m]
    max_sd: 1.0                         # largest safety distance worth rewarding [m]
    rho_distance: 2000.0                # ADMM penalty on the distance constraint I >= 0 [1/m^2]
    rho_rotation: 1.0                   # ADMM penalty on the rotation coupling H = 0
    coupling_range: 2.0                 # the rotation coupling binds obstacles nearer the planned rectangle than this; farther ones leave the heading free [m]
    max_iterations: 4                   # ADMM iterations per planning step at most
    tolerance: 0.02                     # ADMM stops when constraint residual and position change are below [m]
    max_obstacles: 5                    # most obstacles in the problem: the nearest in range
    circle_sides: 8                     # sides of the circumscribed polygon standing for a circle
    inclusion_radius: 0.0               # obstacles nearer the car than this enter [m]; 0 = auto: horizon reach at top speed + footprint + max_sd
    max_steer_rate: 1.5                 # steering rate limit of the model [rad/s]
    qp_solver: osqp                     # QP solver of the trajectory step: osqp | qrqp | proxqp
    clearance_slack: 0.05               # a plan nearer an obstacle than min_sd minus this (true rectangle) is not converged [m]
    plan_tail: true                     # append the reference path from the horizon end to the goal, so the plan outlasts any controller horizon

# The MPC controller: MDD-I by default.
mpc_controller:
  ros__parameters:
    control_rate: 10.0                  # Hz; the OCP step dt should be 1 / control_rate
    step_on_obstacles: true             # step as soon as a new obstacle set arrives (scan-synchronised); the timer steps only when none came for obstacles_timeout
    obstacles_timeout: 0.12             # s, with step_on_obstacles: the timer steps when no obstacle set came for this long (over one control period)
    obstacles_max_age: 0.5              # s, no obstacle set came for this long, or none yet (perception silent or rejecting every scan): brake
    odom_timeout: 0.3                   # s; older odometry -> brake
    tracks_timeout: 0.3                 # s; obstacles/tracks older than this (or with no stamp near the obstacles') -> every obstacle taken as static, counted tracks_stale
    command_latency: 0.02               # s; from the timer to the command reaching the driver (compute + transport); the state is predicted to then, and the actuator_dead_time after it
    step_timeout: 0.08                  # s; a step not done this long after it began: command a stop now (step_late), let it end in the background (step_busy meanwhile)
    goal_tolerance: 0.5                 # m; within this of the last plan pose, hold still
    cmd_vel_stamped: true               # publish TwistStamped (false: plain Twist)
    publish_drive: true                 # also publish ackermann drive where ackermann_msgs imports
    base_frame: base_link               # frame of cmd_vel
    odom_frame: odom                    # frame of plan, obstacles and local_plan
    autostart: true                     # configure and activate at start-up (false: wait for a lifecycle manager)
    formulation: mdd1                   # mdd1 | mdd2 | mpc_dcbf
    solver: fatrop_jit                  # ipopt_default (the paper: default options, cold start) | ipopt | ipopt_jit | fatrop | fatrop_jit
    horizon: 11                         # N, prediction steps
    cbf_horizon: 10                     # N_CBF, steps with obstacle constraints (<= N)
    gamma: 0.9                          # DCBF decay rate per step, 0 <= gamma < 1
    dt: 0.1                             # step of the prediction model and of control [s]
    weight_position: 1.0                # tracking weight on x and y [1/m^2]
    weight_speed: 1.0                   # tracking weight on v [s^2/m^2]
    weight_heading: 1.0                 # tracking weight on theta [1/rad^2]
    weight_accel: 0.1                   # input weight on a
    weight_steer: 0.1                   # input weight on delta
    weight_accel_rate: 0.1              # input-rate weight on a
    weight_steer_rate: 1.0              # input-rate weight on delta
    weight_terminal: 2.0                # terminal weight, a multiple of the tracking weights
    weight_slack: 10.0                  # p_omega of the relaxation cost p_omega (omega - 1)^2
    clearance_margin: 0.3               # distance the true footprint keeps from obstacles [m]
    inclusion_radius: 0.0               # D_safe: obstacles nearer than this enter the OCP [m]; 0 = auto: braking distance + horizon reach + footprint + margin
    max_obstacles: 3                    # most obstacle slots in the OCP: the nearest ones in range enter
    facets_per_obstacle: 3              # halfspaces per slot: the facets facing the horizon (fewer = larger obstacle, safe)
    circle_sides: 8                     # sides of the circumscribed polygon that stands for a circle
    footprint_discs: 2                  # mpc_dcbf: discs along the car axis, each covering its piece of the car
    cover_tolerance: 0.1               # m, mdd1: how much wider than the car its capsule cover is (its centres move in from the bumpers as this grows)
    dual_bound: 10.0                    # upper bound of the dual variables (keeps unused rows bounded)
    dcbf_sharpness: 10.0                # mpc_dcbf: log-sum-exp sharpness of the smooth distance [1/m]
    max_steer_rate: 1.5                 # steering rate limit in the model [rad/s] (the car has one)
    max_iter: 100                       # solver iteration limit
    tolerance: 0.0001                   # solver tolerance (tuned solvers)
    acceptable_tolerance: 0.001         # solver acceptable tolerance (tuned solvers)
    feasible_tolerance: 0.0001          # an unconverged solve whose iterate violates nothing by more than this is used (feasible, not optimal; plan checks still apply); 0 = only converged solves
    codegen_dir: ''                     # cache of compiled OCPs for the *_jit solvers; '' = ~/.cache/nmpcb/codegen
    deadline: 0.05                      # wall-time budget of one solve [s]; a later result is not used
    fallback_steps: 5                   # steps the previous plan may stand in for a failed solve before the car brakes (as much as checks clear)
    stop_margin: 0.1                    # clearance of the true footprint that the braking part of a certified stop keeps [m]
    stop_headway: 0.15                  # s; a stop also keeps the distance covered in this time at its starting speed (the driver's latency and speed lag, which the braking model leaves out; never more than the gap the car has)
    stop_check_spacing: 0.1             # travel between checked poses of a stop [m]
    driver_timeout: 0.2                 # the driver's cmd_vel watchdog [s]: every command must leave a clear stop even if it is the last (the car holds it this long, then brakes); 0 = trust the next command to come
    actuator_dead_time: 0.0             # s; from a command reaching the driver to the car following it (identify it: `nmpcb check BAG`, speed_response.dead_time_s); each step is computed for the state the car will be in then
    speed_time_constant: 0.0            # s; first-order lag of the car's speed behind cmd_vel's (speed_response.time_constant_s): setpoints lead by it, the prediction and every stop follow it; 0 = tracked at the limit
    predict_obstacles: true             # moving obstacles (a velocity from obstacles/tracks) are predicted along the horizon and the stop checks, their margin growing with the velocity's uncertainty; false = every obstacle stays where it was seen
    prediction_margin_gain: 1.0         # standard deviations of a moving obstacle's speed estimate by which its margin grows per second of prediction
    prediction_margin_cap: 0.3          # m, most a moving obstacle's margin grows by
    prediction_stand_time: 2.0          # s, a solve whose stops a moving obstacle reaches is refused for braking only if the braking car then stands clear of them this long (one that stops in a walker's way is struck there); else it is used, its stops certified against the rest

# MCAP recording, laid out as `ros2 bag record -s mcap` writes it.
mcap_recorder:
  ros__parameters:
    output: ''                # bag folder to create; '' = rosbag2_YYYY_MM_DD-HH_MM_SS in the cwd
    topics: ''                # topics to record, e.g. 'scan odom cmd_vel'; '' = every topic found
    exclude: ''               # regular expression; matching topic names are not recorded
    include_hidden: false     # also record hidden topics (a name part starting with _)
    compression: none         # chunk compression: none, zstd or lz4
    chunk_size: 1048576       # bytes of a chunk before it is written out
    max_bag_size: 0           # split into a new .mcap after this many data bytes; 0 = never
    # The MCAP writer keeps an index record (~2 KB) of every flushed chunk until its file is finished:
    # a new file every 5 minutes keeps the recorder's memory flat however long it records.
    max_bag_duration: 300.0   # split after this many seconds of messages; 0 = never
    flush_period: 0.5         # s between flushes: the most a crash or kill can lose
    fsync: false              # fsync on every flush too (survives power loss; costs disk I/O)
    discovery_period: 1.0     # s between looks for new topics and publishers
    subscription_depth: 100   # history depth of each recording subscription (it must hold a drain period's messages)
    drain_period: 0.1         # s between takes of what the subscriptions hold

# cmd_vel -> AckermannDriveStamped on `drive`, for drivers that take that (where ackermann_msgs exists).
ackermann_adapter:
  ros__parameters:
    cmd_vel_stamped: true         # cmd_vel is TwistStamped (false: plain Twist)
    command_timeout: 0.2          # s without a fresh cmd_vel -> zero speed, steering held (watchdog)
    publish_rate: 50.0            # Hz, drive is republished so the driver always holds a fresh command
    frame_id: base_link           # header.frame_id of drive

# The live view (nmpcb demo/robot/replay --view): the graph's topics over the Foxglove WebSocket
# protocol, layout docs/foxglove/nmpcb.json. Loopback only: from another machine, an SSH tunnel.
live_view:
  ros__parameters:
    host: 127.0.0.1           # address the server binds to; 127.0.0.1 = this machine only (0.0.0.0 serves the car's topics to every network it is on)
    port: 8765                # TCP port; in Foxglove: Open connection, Foxglove WebSocket, ws://localhost:8765; 0 = any free
    topics: ''                # topics to serve, e.g. 'scan odom plan'; '' = every topic found
    exclude: ''               # regular expression; matching topic names are not served
    discovery_period: 1.0     # s between looks for new topics and for what the clients subscribe to
    drain_period: 0.05        # s between takes of what the subscriptions hold (only while a client watches)
    subscription_depth: 10    # history depth of each subscription (it must hold a drain period's messages)
    laser_frame: laser        # frame_id of the scans (for the transforms the view makes where there is no tf)
    mount_x: 1.5              # m, laser position in base_link (as scan_to_polygons')
    mount_y: 0.0              # m, laser position in base_link
    mount_yaw: 0.0            # rad, laser heading in base_link
