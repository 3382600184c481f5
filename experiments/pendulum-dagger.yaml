# DAgger on gymnasium's inverted pendulum: an MLP student from the states it visits, each labelled
# by 3 iLQR iterations over 1 s towards the upright at rest; it balances for the whole episode
# from its third DAgger iteration (8 trial iterations each: the visit, then the expert's).
name: pendulum-dagger
algorithm: dagger
task: InvertedPendulum-v5
policy: {type: mlp, hidden: [32, 32]}
seeds: [0]
budget: {iterations: 40}
params: {episodes: 4, every: 5, states: 32, horizon: 1.0, expert_iterations: 3, epochs: 50, velocity_cost: 0.1}
