# Default training preset: many arenas, few large gradient steps in bfloat16 where the CPU has
# AMX or AVX512-BF16 (its throughput on each kind of CPU: benchmarks/RESULTS.md). Every key: mrta/train/config.py. `sample_efficient` is the older,
# slower-per-frame preset.
exp_name: run                 # runs/<exp_name>/
runs_dir: runs                # parent of run directories
resume: none                  # none | auto | path/to/checkpoint.pt
init_from: none               # none | path/to/checkpoint.pt: start from its weights (a fine-tune)
seed: 0                       # seeds torch, numpy, the environments and the collector
device: cpu                   # cpu | cuda[:N]
env:
  scenario: full              # configs/scenarios/<name>.yaml or a path
  overrides:                  # scenario overrides (configs/scenarios keys)
    robots:
      max_reverse_speed: 0.0  # linear bins 0 .. 0.26 m/s, forward only (a TurtleBot3 drives forward)
    observation:
      lidar_bins: 90          # min-pool 360 beams to 90 bins (a smaller lidar encoder)
    reward:
      terms:                  # replaces the paper's eq. 4-8, which pay for hovering near a goal
        assigned_progress: {weight: 1.0}         # 10 x metres gained towards the goal the team's matching assigns
        obstacle: {weight: 0.2, clip_max: 0.0}   # eq. 6 as a pure penalty (below 0.49 m)
        time: {weight: 0.1}                      # -0.1 t / T_max: hurry
  deploy:                     # scenario overrides wherever the trained policy runs outside training (eval, ONNX, robot); never in training
    robots:                   # the safety layers under the policy, each reading only what a robot has (docs/paper-deviations.md)
      stall_recovery: 1.5     # a robot stalled for 2 s turns in place towards open space for 1.5 s
      held_goal_margin: 0.01  # keep 1 cm outside the tolerance of goals other robots hold
      mover_shield: 1.0       # replace commands a tracked mover, extrapolated 1 s, would run into
      mover_shield_tracks: scan  # the shield's movers: each robot's own tracks from its scans
      stop_distance: 0.005    # collision monitor: linear speed capped 5 mm short of the scan's returns
  num_envs: 512               # arenas per environment (32 steps each per batch)
  compile: true               # torch.compile the simulator (seconds once per process)
collector:
  backend: auto               # local | multiprocess | ray | auto (local for 0 workers, else multiprocess)
  num_workers: 0              # worker processes of the multiprocess backend (0: collect in this process)
  frames_per_batch: 16384     # environment steps per batch (all workers)
  total_frames: 10000000      # environment steps to train for
  threads_per_worker: 1       # torch threads per worker process
ray:                          # collector.backend=ray only (docs/distributed.md)
  address: null               # null: a local Ray instance sized to the run | auto | host:port | ray://host:port
  num_collectors: 2           # remote collector actors, env.num_envs arenas each
  num_cpus: 1                 # CPUs Ray reserves per collector (its torch threads)
  num_gpus: 0.0               # GPUs Ray reserves per collector (the collectors step on CPU)
  runtime_env: {}             # Ray runtime_env for the workers, e.g. {pip: [mrta]}; empty: mrta installed there
model:
  preset: default             # default (small, fast) | paper (1.18 M parameters)
  precision: auto             # float32 | bfloat16 | auto (bfloat16 with CUDA or a CPU with AMX or AVX512-BF16)
  memory: none                # none | gru | lstm: a recurrent core between trunk and heads (needs observation history 1)
  critic: decentralized       # decentralized | centralized: the value head also reads the teammates' mean trunk output
  goals: flat                 # flat | set: one token per goal through a DeepSets encoder (any goal order)
ppo:
  loss: ClipPPOLoss           # ClipPPOLoss | KLPENPPOLoss | PPOLoss | A2CLoss | package.module:Class
  loss_kwargs: {}             # extra keyword arguments of the loss module
  gamma: 0.99                 # discount
  lmbda: 0.95                 # GAE lambda
  epochs: 2                   # passes over each batch
  minibatch_size: 4096        # acting agent-steps per gradient step
  microbatch_size: 0          # agent-steps per forward/backward within a minibatch, gradients summed (0: all at once)
  lr: 0.001                   # Adam learning rate (few, large steps)
  lr_decay: 0.97              # lr factor per lr_decay_steps optimizer steps (1: constant)
  lr_decay_steps: 1000        # optimizer steps per lr_decay factor
  max_grad_norm: 0.5          # gradient clipping
  clip_epsilon: 0.2           # PPO clip range
  critic_coeff: 0.5           # value loss weight (c1)
  entropy_coeff: 0.01         # entropy bonus weight (c2)
  normalize_advantage: true   # standardize advantages per minibatch
logger:
  backend: csv                # csv | wandb | tensorboard | none
  wandb_mode: offline         # offline | online | disabled
  wandb_project: mrta         # wandb project
  progress_bar: true          # tqdm bar with frames, fps, success rate
checkpoint:
  every_frames: 500000        # environment steps between periodic checkpoints
  keep_last: 3                # periodic checkpoints kept (best.pt and last.pt apart)
eval:
  every_frames: 0             # deterministic validation episodes every this many env steps (0: never); best.pt on them
  episodes: 200               # validation episodes per evaluation
  seed: 1001                  # validation seed (docs/results.md#seeds); never the seed results are reported on
  num_envs: 100               # arenas run together (divides episodes)
  final_stage_only: true      # with a curriculum, validate only from its last stage on
