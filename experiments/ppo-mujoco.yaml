# PPO on Hopper and HalfCheetah, 1M env steps x 3 seeds (the learning benchmark of issue 3;
# CleanRL reports 2383 +- 272 and 1443 +- 46 at 1M steps on v4). Hours on 2 cores.
name: ppo-mujoco
algorithm: ppo
task: Hopper-v5
policy: {type: mlp, hidden: [64, 64]}
seeds: [0, 1, 2]
budget: {env_steps: 1000000}
sweep:
  grid: {task: [Hopper-v5, HalfCheetah-v5]}
