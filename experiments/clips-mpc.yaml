# mpc (predictive sampling, 32 samples of 0.5 s) on five more clips from their start, 10 s each
# (all five loop). The noise per clip is the best of three tried on seed 0 (sigma 0.1 or 0.2 at
# each step, or 0.1 at 4 knots): dynamic clips want more of it, flips smoother noise.
name: clips-mpc
algorithm: mpc
task: {imitate: run, reference_init: false}
policy: {type: open_loop, steps: 300}
seeds: [0]
budget: {iterations: 300}
params: {planner: predictive_sampling, horizon: 0.5, samples: 32, root_cost: 1.0}
sweep:
  zip:
    task.imitate: [run, jump, spinkick, cartwheel, backflip]
    params.sigma: [0.2, 0.1, 0.2, 0.2, 0.1]
    params.knots: [0, 4, 0, 0, 4]
dashboard: {motion_every: 50}
checkpoint: {every: 10}
