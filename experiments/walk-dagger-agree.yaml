# walk-dagger.yaml with guided policy search's agreement term: the expert's cost also weighs its
# planned actions' distances from the student's, 0.5 student_cost |u_t - s_t|^2, so that of its
# near-optimal plans it labels one the student can follow. 60 DAgger iterations of 8 trial
# iterations each: the best student's mean length on docs/tracking.md's held-out starts grows with
# them (82 steps of 300 after 15, 111 after 60).
name: walk-dagger-agree
algorithm: dagger
task: {imitate: walk, reference_init: true, episode_seconds: 10}
policy: {type: mlp, hidden: [256, 256]}
seeds: [0]
budget: {iterations: 480}
params: {episodes: 8, every: 5, states: 64, horizon: 0.5, expert_iterations: 3, epochs: 30, velocity_cost: 0.003,
  student_cost: 3}
checkpoint: {every: 40}
dashboard: {motion_every: 40}
