# Model-predictive control of gymnasium's inverted pendulum from each seed's reset: at every control
# step one iLQR iteration over the next 2 s (50 steps), driving the state to the upright at rest,
# for the whole 1,000-step episode. The executed actions are an open_loop policy that
# `choreograph replay RUN --trial c0-sS --seed S` plays from the same reset.
name: pendulum-mpc
algorithm: mpc
task: InvertedPendulum-v5
policy: {type: open_loop, steps: 1000}
seeds: [0, 1, 2]
budget: {iterations: 2001}
params: {planner: ilqr, horizon: 2.0, position_cost: 1.0, velocity_cost: 0.1, action_cost: 0.01}
checkpoint: {every: 100}
