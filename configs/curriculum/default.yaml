# Default curriculum: from one robot in an empty arena to the paper's full task (4 robots,
# 4 goals, 6 cylinders, 6 rectangles, 2 moving obstacles). Schema: mrta/curriculum/stages.py.
# Each stage's `scenario` overrides the training environment's scenario (env.scenario plus
# env.overrides, `full` by default), which fixes the slots: 4 robots, 4 goals, 6+6 static and
# 2 moving obstacles. Goals are re-drawn every episode in every stage, so the success rate a
# stage is judged on is measured on fresh layouts.
name: default                               # shown in logs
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
      smoothing: 0.0                        # no smoothing across batches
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
      smoothing: 0.0                        # no smoothing
  - name: two_robots                        # first allocation: two robots, two goals
    scenario:
      robots: {count: 2}                    # two active robots (each sees the other)
      goals: {count: 2, resample: every_episode}  # two goals
      static_obstacles: {circles: 3, boxes: 3}    # the same clutter as before
      moving_obstacles: {count: 0}          # nothing moves
      episode: {t_max: 60.0}                # episode limit (s)
    completion_criteria:
      measure: success_rate                 # both goals claimed by distinct robots, no collision
      threshold: 0.8                        # promote at 80% success
      window: 200                           # over the stage's last 200 episodes
      min_episodes: 200                     # and not before 200 episodes of it
      smoothing: 0.0                        # no smoothing
    replay: 0.1                             # 10% of episodes from the single-robot stages
  - name: three_robots                      # a third robot in the same clutter
    scenario:
      robots: {count: 3}                    # three active robots
      goals: {count: 3, resample: every_episode}  # three goals
      static_obstacles: {circles: 3, boxes: 3}    # the same clutter as before
      moving_obstacles: {count: 0}          # nothing moves
      episode: {t_max: 60.0}                # episode limit (s)
    completion_criteria:
      measure: success_rate                 # every goal claimed, no collision
      threshold: 0.75                       # promote at 75% success
      window: 200                           # over the stage's last 200 episodes
      min_episodes: 200                     # and not before 200 episodes of it
      smoothing: 0.0                        # no smoothing
    replay: 0.1                             # 10% of episodes from the earlier stages
  - name: four_robots                       # the paper's team size, still the lighter clutter
    scenario:
      robots: {count: 4}                    # four active robots
      goals: {count: 4, resample: every_episode}  # four goals
      static_obstacles: {circles: 3, boxes: 3}    # the same clutter as before
      moving_obstacles: {count: 0}          # nothing moves
      episode: {t_max: 90.0}                # episode limit (s)
    completion_criteria:
      measure: success_rate                 # every goal claimed, no collision
      threshold: 0.7                        # promote at 70% success
      window: 200                           # over the stage's last 200 episodes
      min_episodes: 200                     # and not before 200 episodes of it
      smoothing: 0.0                        # no smoothing
    replay: 0.1                             # 10% of episodes from the earlier stages
  - name: four_robots_cluttered             # the paper's static clutter: 6 cylinders, 6 rectangles
    scenario:
      robots: {count: 4}                    # four active robots
      goals: {count: 4, resample: every_episode}  # four goals
      static_obstacles: {circles: 6, boxes: 6}    # the paper's static obstacles
      moving_obstacles: {count: 0}          # nothing moves yet
      episode: {t_max: 120.0}               # the paper's limit (s)
    completion_criteria:
      measure: success_rate                 # every goal claimed, no collision
      threshold: 0.6                        # promote at 60% success
      window: 200                           # over the stage's last 200 episodes
      min_episodes: 200                     # and not before 200 episodes of it
      smoothing: 0.0                        # no smoothing
    replay: 0.1                             # 10% of episodes from the earlier stages
  - name: full_task                         # the paper's task: 4 robots, 4 goals, 12 static, 2 moving
    scenario:
      goals: {resample: every_episode}      # fresh layouts (the paper re-draws only after a success)
    replay: 0.1                             # 10% of episodes from the earlier stages
