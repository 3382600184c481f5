# mpc with the iLQR planner (experiments/walk-mpc-ilqr.yaml's) on five more clips from their
# start, 10 s each (all five loop).
name: clips-mpc-ilqr
algorithm: mpc
task: {imitate: run, reference_init: false}
policy: {type: open_loop, steps: 300}
seeds: [0]
budget: {iterations: 601}
params: {planner: ilqr, horizon: 0.5, position_cost: 1.0, velocity_cost: 0.003, action_cost: 0.01}
sweep:
  zip:
    task.imitate: [run, jump, spinkick, cartwheel, backflip]
dashboard: {motion_every: 100}
checkpoint: {every: 20}
