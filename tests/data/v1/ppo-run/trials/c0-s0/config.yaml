name: old-ppo
algorithm: ppo
task: InvertedPendulum-v5
policy:
  type: mlp
  hidden:
  - 8
budget:
  episodes: null
  env_steps: null
  iterations: 2
params:
  frames_per_batch: 128
  num_envs: 2
  epochs: 1
  minibatch_size: 64
  anneal_lr: false
seed: 0
