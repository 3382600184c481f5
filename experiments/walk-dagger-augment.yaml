# walk-dagger.yaml with 16 perturbed copies of each labelled state (Mordatch et al. 2015),
# labelled by the expert's feedback there, u_0 + K_0 dx: 17 times the labels for the same plans.
# 15 DAgger iterations of 9 trial iterations each (the visit, the expert's 7, the copies').
name: walk-dagger-augment
algorithm: dagger
task: {imitate: walk, reference_init: true, episode_seconds: 10}
policy: {type: mlp, hidden: [256, 256]}
seeds: [0]
budget: {iterations: 135}
params: {episodes: 8, every: 5, states: 64, horizon: 0.5, expert_iterations: 3, epochs: 30, velocity_cost: 0.003,
  augment: 16, augment_position: 0.02, augment_velocity: 0.2}
checkpoint: {every: 9}
dashboard: {motion_every: 45}
