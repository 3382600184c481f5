name: old-ppo
algorithm: ppo
task: InvertedPendulum-v5
policy:
  type: mlp
  hidden:
  - 8
seeds:
- 0
budget:
  iterations: 2
params:
  frames_per_batch: 128
  num_envs: 2
  epochs: 1
  minibatch_size: 64
  anneal_lr: false
checkpoint:
  every: 1
  keep: 2
dashboard:
  motion_every: 0
