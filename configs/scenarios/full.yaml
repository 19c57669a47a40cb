# The paper's full task (section 3.1): a 5 m x 5 m arena, 4 TurtleBot3 Waffle Pi robots,
# 4 goals, static obstacles and 2 moving obstacles. Default (fast) observation preset.
name: full                      # scenario name, shown in logs
arena:
  size: 5.0                     # side of the square arena (m)
robots:
  slots: 4                      # agent slots (fixed for a run)
  count: 4                      # active robots
  radius: 0.2                   # collision radius (m)
  max_linear_speed: 0.26        # m/s at action +1 (Waffle Pi limit)
  max_angular_speed: 1.82       # rad/s at action +1 (Waffle Pi limit)
  stop_distance: null           # collision monitor margin (m): linear speed capped short of the scan's returns; null: off
  mover_shield: null            # mover shield horizon (s): unsafe commands replaced; the movers it reads: mover_shield_tracks; null: off
  mover_shield_tracks: simulator  # movers the shield reads: simulator (true, or played by the keys below) | scan (each robot's own tracks from its scans)
  mover_shield_margin: 0.05     # free distance (m) to every mover a command must keep over the horizon to pass
  mover_shield_delay: 0.0       # age (s) of the mover tracks the shield reads (a tracker's latency), brought forward to now; 0: current
  mover_shield_seen_only: false # shield reads only the movers its robot's last scan returns from (a tracker's view); false: all
  mover_shield_position_noise: 0.0  # std (m) of a fresh Gaussian error on each mover coordinate the shield reads, each step; 0: exact
  mover_shield_velocity_noise: 0.0  # std (m/s) of the same on each velocity component; 0: exact
  held_goal_margin: null        # keep-out (m): linear speed capped so a robot's centre stays this far outside the tolerance of goals others hold; null: off
  stall_recovery: null          # seconds a robot stalled for 2 s (within 2 cm) turns in place towards open space; null: off
goals:
  slots: 4                      # goal slots (fixed for a run)
  count: 4                      # active goals (= robots in the paper)
  tolerance: 0.25               # reach radius around a goal (m)
  resample: on_success          # on_success (paper training) | every_n_episodes (paper test) | every_episode
  resample_every: 5             # n for every_n_episodes
static_obstacles:
  circles: 6                    # cylinders
  boxes: 6                      # rectangles
  circle_radius: [0.1, 0.25]    # cylinder radius range (m)
  box_half_size: [0.1, 0.25]    # rectangle half-side range (m), drawn per side
  rotate_boxes: true            # random rectangle yaw
moving_obstacles:
  count: 2                      # moving cylinders (paper: 2)
  radius: 0.2                   # their radius (m)
  speed: 0.2                    # their speed (m/s), or [low, high]: each drawn from it every episode
  motion: bounce                # bounce (reflect off walls and obstacles) | waypoints
spawn:
  obstacle_gap: 0.45            # free gap between obstacles and to walls (m); > robot diameter keeps passages
  robot_clearance: 0.15         # free gap around a spawned robot (m)
  goal_clearance: 0.1           # free gap around a robot parked on a goal (m)
  min_robot_goal_distance: 1.0  # no goal closer than this to a spawned robot (m)
  moving_clearance: 0.6         # moving obstacles start this far from robots (m)
episode:
  t_max: 120.0                  # time limit (s), paper T_max
  control_period: 0.1           # seconds per action
  collision_rule: end_episode   # end_episode (paper) | end_agent
lidar:
  beams: 360                    # LDS-01: 360 beams over 360 degrees
  range_min: 0.12               # m
  range_max: 3.5                # m
  noise_std: 0.0                # Gaussian noise on each reading (m)
observation:
  history: 1                    # frames stacked (paper preset: 75)
  lidar_bins: null              # readings after min-pooling adjacent beams (null: one per beam)
  claimed_flags: true           # per-goal "claimed" flag (not in the paper)
  hide_claimed: false           # mask claimed goals out of the other robots' observations
  movers: 0                     # nearest moving obstacles tracked per robot (centre, velocity; not in the paper); 0: none
  assignment: false             # one-hot of this robot's goal in the team's min-total-distance matching (not in the paper)
reward:
  goal: 100.0                   # reaching an unclaimed goal (eq. 3)
  goal_unmatched: null          # instead of goal, for a claim the team's matching gave another robot; null: goal
  occupied_goal: 0.0            # at a goal another robot holds (eq. 3)
  collision: -100.0             # any collision (eq. 3)
  terms:                        # motion terms, summed while driving (eq. 3)
    distance: {weight: 1.0}     # eq. 4: 7 * 0.05^(d/d0)
    heading: {weight: 1.0}      # eq. 5 (missing in the paper): cos(bearing)
    obstacle: {weight: 1.0}     # eq. 6: 2.46 log10(min lidar) + 0.76
    others: {weight: 1.0}       # eq. 7: max(0.5 log10(nd/nd0), -10)
    time: {weight: 1.0}         # eq. 8 corrected: -t / T_max
sim:
  backend: torch                # torch: batched kinematic world (training); pymunk: contact physics, CPU (checking)
  compile: auto                 # torch.compile the kernels: true | false | auto (from 32 arenas, eager where compiling fails)
  pymunk_steps: 5               # pymunk backend only: physics steps per control sub-step (20 ms each)
