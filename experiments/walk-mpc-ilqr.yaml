# Model-predictive control of the humanoid on the walk clip from its start by iLQR: at every
# control step one iLQR iteration over the next 0.5 s (15 steps), warm-started from the last plan,
# on the quadratic cost of the state's deviation from the reference state, its first action
# applied, for 10 s (7.5 cycles). Each control step is two iterations (the linearization, then the
# line search), and the first one rolls out the zero plan: 601 for 300 steps.
name: walk-mpc-ilqr
algorithm: mpc
task: {imitate: walk, reference_init: false}
policy: {type: open_loop, steps: 300}
seeds: [0]
budget: {iterations: 601}
params: {planner: ilqr, horizon: 0.5, position_cost: 1.0, velocity_cost: 0.003, action_cost: 0.01}
dashboard: {motion_every: 100}
checkpoint: {every: 20}
