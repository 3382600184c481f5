# mpc with the iLQR planner (experiments/walk-mpc-ilqr.yaml's) on the two clips imported from BVH
# that experiments/imported-samcon.yaml names, each over its length.
name: imported-mpc-ilqr
algorithm: mpc
task: {imitate: clips/games105_walk_forward.txt, reference_init: false}
policy: {type: open_loop, steps: 30}
seeds: [0]
budget: {iterations: 61}
params: {planner: ilqr, horizon: 0.5, position_cost: 1.0, velocity_cost: 0.003, action_cost: 0.01}
sweep:
  zip:
    task.imitate: [clips/games105_walk_forward.txt, clips/games105_run_forward.txt]
    policy.steps: [30, 22]
dashboard: {motion_every: 10}
