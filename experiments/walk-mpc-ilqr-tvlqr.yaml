# A time-varying LQR around the first 3.8 s (3 cycles) of the iLQR planner's 10 s walk: ilqr's first
# trajectory is the planner's executed sequence (a_hat), and its first linearization's backward pass
# gives the gains a_t = a_hat_t + K_t (x - x_t) on the full physics state; the trial stops there
# (two iterations: the rollout, the linearization). Where the character stands and faces on the
# floor is not weighed (drift_cost 0). docs/tracking.md measures it from pushed starts of each size,
# beside walk-mpc-ilqr-feedback.yaml's feedback. First run the planner:
#   choreograph run experiments/walk-mpc-ilqr.yaml --run-dir runs/walk-mpc-ilqr
name: walk-mpc-ilqr-tvlqr
algorithm: ilqr
task: {imitate: walk, reference_init: false, episode_seconds: 3.8}
policy: {type: time_varying, steps: 114, a_hat: ../runs/walk-mpc-ilqr/trials/c0-s0}
seeds: [0]
budget: {iterations: 2}
params: {position_cost: 1.0, velocity_cost: 0.01, action_cost: 1.0, drift_cost: 0.0}
