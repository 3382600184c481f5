# ARS V2-t on Hopper with the paper's Hopper values: step 0.01, noise 0.025, 8 directions of which
# the best 4 make the step, observations normalized, the alive bonus (1 per step) taken off the
# returns the step uses. Mania et al. report 3,120 within 1,973 episodes (Hopper-v1).
name: hopper-ars
algorithm: ars
task: Hopper-v5
policy: {type: linear}
seeds: [0, 1, 2]
budget: {episodes: 6000}
params: {step_size: 0.01, noise: 0.025, directions: 8, top: 4, alive_bonus: 1.0}
