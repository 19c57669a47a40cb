# Table 1 of the paper, on the paper's scenario (75-frame observation) and network size.
exp_name: paper               # runs/<exp_name>/
runs_dir: runs                # parent of run directories
resume: none                  # none | auto | path/to/checkpoint.pt
init_from: none               # none | path/to/checkpoint.pt: start from its weights (a fine-tune)
seed: 0                       # seeds everything
device: cpu                   # cpu | cuda[:N]
env:
  scenario: paper             # the full task with O_c 75x4x4, O_o 75x3x4x4, O_l 75x2x360
  overrides: {}               # scenario overrides
  deploy: {}                  # no layers outside training: the paper's policy alone
  num_envs: 16                # arenas (the paper ran one Gazebo world)
  compile: true               # torch.compile the simulator
collector:
  num_workers: 0              # in-process collection
  frames_per_batch: 1024      # 1024 environment steps x 4 robots = 4096 agent-steps (Table 1 batch size)
  total_frames: 1800000       # the paper's run: 1,799,109 time steps
  threads_per_worker: 1       # torch threads per worker process
model:
  preset: paper               # 1,179,569 parameters (paper: 1,179,347)
  precision: float32          # float32 | bfloat16 | auto (bfloat16 with CUDA or a CPU with AMX or AVX512-BF16)
  memory: none                # none | gru | lstm: a recurrent core between trunk and heads (needs observation history 1)
  critic: decentralized       # decentralized | centralized: the value head also reads the teammates' mean trunk output
  goals: flat                 # flat | set: one token per goal through a DeepSets encoder (any goal order)
ppo:
  loss: ClipPPOLoss           # Algorithm 1: clipped surrogate
  loss_kwargs: {}             # extra keyword arguments
  gamma: 0.95                 # Table 1
  lmbda: 1.0                  # Algorithm 1 uses the plain discounted return minus the value
  epochs: 5                   # Table 1
  minibatch_size: 4096        # Table 1 batch size
  microbatch_size: 128        # 32 forward/backward passes per Table 1 minibatch, gradients summed (memory: benchmarks/RESULTS.md)
  lr: 0.00001                 # Table 1
  lr_decay: 0.96              # Table 1
  lr_decay_steps: 1000        # Table 1
  max_grad_norm: 0.5          # not in the paper; a safety net
  clip_epsilon: 0.2           # Table 1
  critic_coeff: 0.5           # Table 1 c1
  entropy_coeff: 0.01         # Table 1 c2
  normalize_advantage: false  # not in the paper
logger:
  backend: csv                # csv | wandb | tensorboard | none
  wandb_mode: offline         # offline | online | disabled
  wandb_project: mrta         # wandb project
  progress_bar: true          # tqdm bar
checkpoint:
  every_frames: 100000        # environment steps between checkpoints
  keep_last: 3                # periodic checkpoints kept
