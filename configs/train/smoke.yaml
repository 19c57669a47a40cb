# Smoke preset: two tiny iterations, well under a minute on a 2-core CPU (used by the tests).
exp_name: smoke               # runs/<exp_name>/
runs_dir: runs                # parent of run directories
resume: none                  # none | auto | path/to/checkpoint.pt
init_from: none               # none | path/to/checkpoint.pt: start from its weights (a fine-tune)
seed: 0                       # seeds everything
device: cpu                   # cpu | cuda[:N]
env:
  scenario: single            # one robot, one goal, empty arena
  overrides: {episode: {t_max: 2.0}}  # 20-step episodes, so a smoke run sees episodes end
  deploy:                     # scenario overrides wherever the trained policy runs outside training (eval, ONNX, robot); never in training
    robots:                   # the safety layers under the policy, each reading only what a robot has (docs/paper-deviations.md)
      stall_recovery: 1.5     # a robot stalled for 2 s turns in place towards open space for 1.5 s
      held_goal_margin: 0.01  # keep 1 cm outside the tolerance of goals other robots hold
      mover_shield: 1.0       # replace commands a tracked mover, extrapolated 1 s, would run into
      mover_shield_tracks: scan  # the shield's movers: each robot's own tracks from its scans
      stop_distance: 0.005    # collision monitor: linear speed capped 5 mm short of the scan's returns
  num_envs: 8                 # arenas
  compile: false              # no compilation: the run is too short to pay for it
collector:
  num_workers: 0              # in-process collection
  frames_per_batch: 256       # environment steps per batch
  total_frames: 512           # two iterations
  threads_per_worker: 1       # torch threads per worker process
model:
  preset: default             # default | paper
  precision: float32          # float32 | bfloat16 | auto (bfloat16 with CUDA or a CPU with AMX or AVX512-BF16)
  memory: none                # none | gru | lstm: a recurrent core between trunk and heads (needs observation history 1)
  critic: decentralized       # decentralized | centralized: the value head also reads the teammates' mean trunk output
  goals: flat                 # flat | set: one token per goal through a DeepSets encoder (any goal order)
ppo:
  loss: ClipPPOLoss           # the loss module
  loss_kwargs: {}             # its extra keyword arguments
  gamma: 0.99                 # discount
  lmbda: 0.95                 # GAE lambda
  epochs: 2                   # passes over each batch
  minibatch_size: 128         # acting agent-steps per gradient step
  microbatch_size: 0          # agent-steps per forward/backward within a minibatch (0: all at once)
  lr: 0.0003                  # Adam learning rate
  lr_decay: 1.0               # lr factor per lr_decay_steps
  lr_decay_steps: 1000        # optimizer steps per lr_decay factor
  max_grad_norm: 0.5          # gradient clipping
  clip_epsilon: 0.2           # PPO clip range
  critic_coeff: 0.5           # value loss weight
  entropy_coeff: 0.01         # entropy bonus weight
  normalize_advantage: true   # standardize advantages
logger:
  backend: csv                # csv | wandb | tensorboard | none
  wandb_mode: offline         # offline | online | disabled
  wandb_project: mrta         # wandb project
  progress_bar: false         # no bar in tests
checkpoint:
  every_frames: 256           # a checkpoint every iteration
  keep_last: 2                # periodic checkpoints kept
