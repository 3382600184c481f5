# The iLQR planner of walk-mpc-ilqr.yaml from the pushed starts walk-mpc-ilqr-feedback.yaml's
# policy is judged on (docs/tracking.md): the clip's start, the root's velocity pushed by 0.3 m/s
# times a standard normal per axis, for 3.8 s (3 cycles), the trial's seed drawing the push. Its
# seeds are the first 20 of the held-out pushes: the planner's own share of them, beside the share
# of the policies that run without it.
name: walk-mpc-ilqr-pushed
algorithm: mpc
task: {imitate: walk, reference_init: false, perturb_start: 0.3, episode_seconds: 3.8}
policy: {type: open_loop, steps: 114}
seeds: [1000000, 1000001, 1000002, 1000003, 1000004, 1000005, 1000006, 1000007, 1000008, 1000009,
  1000010, 1000011, 1000012, 1000013, 1000014, 1000015, 1000016, 1000017, 1000018, 1000019]
budget: {iterations: 229}
params: {planner: ilqr, horizon: 0.5, position_cost: 1.0, velocity_cost: 0.003, action_cost: 0.01}
