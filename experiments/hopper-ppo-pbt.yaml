# Population-based training of PPO on Hopper: 8 trials (a grid of two learning rates x 4 seeds);
# every 100k env steps the worst two continue from the best two's state with the learning rate and
# entropy bonus perturbed (README: "Searches, early stopping and population-based training").
# Hours on 2 cores.
name: hopper-ppo-pbt
algorithm: ppo
task: Hopper-v5
policy: {type: mlp, hidden: [64, 64]}
seeds: [0, 1, 2, 3]
budget: {env_steps: 1000000}
params: {entropy_coef: 0.001}
sweep:
  grid: {params.lr: [0.0001, 0.0003]}
schedule:
  type: pbt
  metric: mean_return
  every: {env_steps: 100000}
  quantile: 0.25
  perturb: {params.lr: [0.8, 1.25], params.entropy_coef: [0.8, 1.25]}
  seed: 0
