# The default ladder with the moving obstacles from the third stage on instead of only in the
# last one: a single robot first meets them alone, and every multi-robot stage keeps at least
# one, so evasion is learnt while the team is small; the paper's dense clutter comes with one
# mover before the full task's two. Stages that contain movers also carry a
# frame cap, since a strike the robot cannot escape keeps the success rate below any threshold.
# Schema: mrta/curriculum/stages.py; slots as in default.yaml (the `full` scenario's).
name: movers_early                          # shown in logs
stages:
  - name: one_robot_empty                   # learn to drive to a goal
    scenario:
      robots: {count: 1}                    # one active robot
      goals: {count: 1, resample: every_episode}  # one goal, a new one each episode
      static_obstacles: {circles: 0, boxes: 0}    # empty arena
      moving_obstacles: {count: 0}          # nothing moves
      episode: {t_max: 30.0}                # short episodes: the goal is at most 7 m away (s)
    completion_criteria:
      measure: success_rate                 # fraction of episodes ending with every goal claimed
      threshold: 0.9                        # promote at 90% success
      window: 100                           # over the stage's last 100 episodes
      min_episodes: 100                     # and not before 100 episodes of it
  - name: one_robot_static                  # learn to avoid what the lidar sees
    scenario:
      robots: {count: 1}                    # one active robot
      goals: {count: 1, resample: every_episode}  # one goal, a new one each episode
      static_obstacles: {circles: 3, boxes: 3}    # half the paper's clutter
      moving_obstacles: {count: 0}          # nothing moves
      episode: {t_max: 45.0}                # episode limit (s)
    completion_criteria:
      measure: success_rate                 # fraction of successful episodes
      threshold: 0.85                       # promote at 85% success
      window: 200                           # over the stage's last 200 episodes
      min_episodes: 200                     # and not before 200 episodes of it
  - name: one_robot_moving                  # the paper's two moving cylinders, one robot
    scenario:
      robots: {count: 1}                    # one active robot
      goals: {count: 1, resample: every_episode}  # one goal, a new one each episode
      static_obstacles: {circles: 3, boxes: 3}    # half the paper's clutter
      moving_obstacles: {count: 2}          # both moving cylinders
      episode: {t_max: 45.0}                # episode limit (s)
    completion_criteria:
      measure: success_rate                 # fraction of successful episodes
      threshold: 0.85                       # promote at 85% success
      window: 200                           # over the stage's last 200 episodes
      min_episodes: 200                     # and not before 200 episodes of it
    max_frames: 2000000                     # or after 2 M environment steps of the stage
    replay: 0.1                             # 10% of episodes from the earlier stages
  - name: two_robots                        # first allocation, one moving cylinder
    scenario:
      robots: {count: 2}                    # two active robots (each sees the other)
      goals: {count: 2, resample: every_episode}  # two goals
      static_obstacles: {circles: 3, boxes: 3}    # the same clutter as before
      moving_obstacles: {count: 1}          # one moving cylinder
      episode: {t_max: 60.0}                # episode limit (s)
    completion_criteria:
      measure: success_rate                 # both goals claimed by distinct robots, no collision
      threshold: 0.75                       # promote at 75% success
      window: 200                           # over the stage's last 200 episodes
      min_episodes: 200                     # and not before 200 episodes of it
    max_frames: 4000000                     # or after 4 M environment steps of the stage
    replay: 0.1                             # 10% of episodes from the earlier stages
  - name: three_robots                      # a third robot, one moving cylinder
    scenario:
      robots: {count: 3}                    # three active robots
      goals: {count: 3, resample: every_episode}  # three goals
      static_obstacles: {circles: 3, boxes: 3}    # the same clutter as before
      moving_obstacles: {count: 1}          # one moving cylinder
      episode: {t_max: 60.0}                # episode limit (s)
    completion_criteria:
      measure: success_rate                 # every goal claimed, no collision
      threshold: 0.7                        # promote at 70% success
      window: 200                           # over the stage's last 200 episodes
      min_episodes: 200                     # and not before 200 episodes of it
    max_frames: 3000000                     # or after 3 M environment steps of the stage
    replay: 0.1                             # 10% of episodes from the earlier stages
  - name: four_robots                       # the paper's team and movers, the lighter clutter
    scenario:
      robots: {count: 4}                    # four active robots
      goals: {count: 4, resample: every_episode}  # four goals
      static_obstacles: {circles: 3, boxes: 3}    # the same clutter as before
      moving_obstacles: {count: 2}          # both moving cylinders
      episode: {t_max: 90.0}                # episode limit (s)
    completion_criteria:
      measure: success_rate                 # every goal claimed, no collision
      threshold: 0.6                        # promote at 60% success
      window: 200                           # over the stage's last 200 episodes
      min_episodes: 200                     # and not before 200 episodes of it
    max_frames: 3000000                     # or after 3 M environment steps of the stage
    replay: 0.1                             # 10% of episodes from the earlier stages
  - name: four_robots_cluttered             # the paper's static clutter, one moving cylinder
    scenario:
      robots: {count: 4}                    # four active robots
      goals: {count: 4, resample: every_episode}  # four goals
      static_obstacles: {circles: 6, boxes: 6}    # the paper's static obstacles
      moving_obstacles: {count: 1}          # one moving cylinder
      episode: {t_max: 120.0}               # the paper's limit (s)
    completion_criteria:
      measure: success_rate                 # every goal claimed, no collision
      threshold: 0.6                        # promote at 60% success
      window: 200                           # over the stage's last 200 episodes
      min_episodes: 200                     # and not before 200 episodes of it
    max_frames: 3000000                     # or after 3 M environment steps of the stage
    replay: 0.1                             # 10% of episodes from the earlier stages
  - name: full_task                         # the paper's task: 4 robots, 4 goals, 12 static, 2 moving
    scenario:
      goals: {resample: every_episode}      # fresh layouts (the paper re-draws only after a success)
    replay: 0.1                             # 10% of episodes from the earlier stages
