# The full task with the paper's own observation sizes (section 3.2): 75 frames of history,
# no claimed flags, eq. 8 exactly as printed. Slow by design: ~216 KB of lidar per agent-step.
name: paper                     # scenario name, shown in logs
observation:
  history: 75                   # O_c 75x4x4, O_o 75x3x4x4, O_l 75x2x360
  lidar_bins: 360               # all 360 readings
  claimed_flags: false          # the paper has no claimed flags
goals:
  resample: on_success          # paper training: goals move only after an all-goals episode
reward:
  terms:                        # eq. 4-8 with the paper's constants
    distance: {weight: 1.0}     # eq. 4
    heading: {weight: 1.0}      # eq. 5 (missing in the paper): cos(bearing)
    obstacle: {weight: 1.0}     # eq. 6
    others: {weight: 1.0}       # eq. 7
    time: {weight: 1.0, mode: printed}  # eq. 8 as printed (always 0)
