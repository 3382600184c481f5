name: gymnasium-step-ppo
algorithm: ppo
task: Hopper-v5
policy: {type: mlp, hidden: [16]}
seeds: [0]
budget: {iterations: 3}
params: {frames_per_batch: 256, num_envs: 2, epochs: 1, minibatch_size: 64}
