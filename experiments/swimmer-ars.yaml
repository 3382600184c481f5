# ARS V1 (no observation normalization, every direction used) on Swimmer, with the paper's
# Swimmer values: step 0.02, noise 0.01, 1 direction. Mania et al. report 325 within 427 episodes.
name: swimmer-ars
algorithm: ars
task: Swimmer-v5
policy: {type: linear}
seeds: [0, 1, 2]
budget: {episodes: 1500}
params: {step_size: 0.02, noise: 0.01, directions: 1, top: 1, normalize_obs: false}
