# One robot, one goal, empty arena (like the curriculum's first stage, which limits episodes to
# 30 s): the learning check and the smoke preset.
name: single                    # scenario name, shown in logs
robots:
  slots: 4                      # keep the full task's agent slots so a policy transfers
  count: 1                      # one active robot
goals:
  slots: 4                      # keep the full task's goal slots
  count: 1                      # one active goal
  resample: every_episode       # a new goal every episode
static_obstacles:
  circles: 0                    # no cylinders
  boxes: 0                      # no rectangles
moving_obstacles:
  count: 0                      # no moving obstacles
spawn:
  min_robot_goal_distance: 1.0  # the goal starts at least 1 m away (m)
episode:
  t_max: 60.0                   # shorter limit: the arena is empty (s)
