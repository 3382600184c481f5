# DAgger on the walk clip: an MLP student that tracks walk with no planner, from the states it
# visits in 10 s episodes from seeded times of the clip, each of 64 per DAgger iteration labelled by
# 3 iLQR iterations over 0.5 s (mpc's ilqr planner's cost, but for the root's drift over the floor,
# which the student cannot see). 15 DAgger iterations of 8 trial iterations each (the visit, then
# the expert's).
name: walk-dagger
algorithm: dagger
task: {imitate: walk, reference_init: true, episode_seconds: 10}
policy: {type: mlp, hidden: [256, 256]}
seeds: [0]
budget: {iterations: 120}
params: {episodes: 8, every: 5, states: 64, horizon: 0.5, expert_iterations: 3, epochs: 30, velocity_cost: 0.003}
checkpoint: {every: 8}
dashboard: {motion_every: 40}
