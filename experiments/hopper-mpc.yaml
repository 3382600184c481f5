# Model-predictive control of gymnasium's Hopper on its own reward: at every control step 64
# samples of the next 1 s (125 steps) of actions around the last plan, the best one's first action
# applied (MJPC's predictive sampling), the cost the negative reward plus 10 per step a
# termination took. The reward sees no further than the horizon: README's mpc section says how far
# it hops.
name: hopper-mpc
algorithm: mpc
task: Hopper-v5
policy: {type: open_loop, steps: 1000}
seeds: [0]
budget: {iterations: 1000}
params: {planner: predictive_sampling, horizon: 1.0, samples: 64, sigma: 0.3, fall_cost: 10.0}
checkpoint: {every: 50}
