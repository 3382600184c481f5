# LQR on gymnasium's inverted pendulum: one linearization at rest, the Riccati gain, then the
# state-feedback policy evaluated on seeded resets (every episode balances for its 1,000 steps).
name: pendulum-lqr
algorithm: lqr
task: InvertedPendulum-v5
policy: {type: state_feedback}
seeds: [0, 1, 2]
budget: {iterations: 4}
params: {eval_episodes: 5}
dashboard: {motion_every: 2}
