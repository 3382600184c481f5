# iLQR on gymnasium's inverted pendulum: from each seed's reset, 2 s (50 control steps) of
# trajectory driven to the upright at rest, as time-varying feedback around it.
name: pendulum-ilqr
algorithm: ilqr
task: InvertedPendulum-v5
policy: {type: time_varying, steps: 50}
seeds: [0, 1, 2]
budget: {iterations: 60}
params: {position_cost: 1.0, velocity_cost: 0.1, action_cost: 0.01}
