# iLQR on the walk clip: the first second (30 control steps) from the clip's start optimized
# towards the reference state, as time-varying feedback around the trajectory (its `actions` are
# the open-loop part). mpc's ilqr planner (walk-mpc-ilqr.yaml) tracks the whole clip instead.
name: walk-ilqr
algorithm: ilqr
task: {imitate: walk, reference_init: false}
policy: {type: time_varying, steps: 30}
seeds: [0]
budget: {iterations: 40}
params: {position_cost: 1.0, velocity_cost: 0.01, action_cost: 0.01}
