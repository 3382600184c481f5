# DeepMimic's setting on choreograph's humanoid: PPO tracking the walk clip from reference state
# initialization, with early termination when a body other than the feet touches the ground, and
# exploration noise of 0.14 rad (log std -2) on the PD targets, small as DeepMimic's.
name: walk-ppo
algorithm: ppo
task: {imitate: walk}
policy: {type: mlp, hidden: [256, 256]}
seeds: [0]
budget: {env_steps: 5000000}
params: {frames_per_batch: 4096, num_envs: 16, minibatch_size: 256, epochs: 5, lr: 0.0001, init_log_std: -2.0, eval_every: 10}
checkpoint: {every: 5}
