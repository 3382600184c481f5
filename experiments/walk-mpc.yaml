# Model-predictive control of the humanoid on the walk clip from its start: at every control step,
# 32 samples of the next 0.5 s (15 steps) around the last plan, the best one's first action applied
# (MJPC's predictive sampling), for 10 s (7.5 cycles). The cost adds the root's and the end
# effectors' position errors (1 per metre each) to 1 - reward. The executed actions are an
# open_loop policy.
name: walk-mpc
algorithm: mpc
task: {imitate: walk, reference_init: false}
policy: {type: open_loop, steps: 300}
seeds: [0]
budget: {iterations: 300}
params: {planner: predictive_sampling, horizon: 0.5, samples: 32, sigma: 0.1, root_cost: 1.0, end_effector_cost: 1.0}
dashboard: {motion_every: 50}
checkpoint: {every: 10}
