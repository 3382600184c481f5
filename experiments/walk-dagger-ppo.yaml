# walk-dagger-agree.yaml's student started as PPO's walker (walk-ppo.yaml's best policy, whose layers
# it has) rather than from zero: its visits go where a policy that already walks goes, for the whole
# clip, and the expert's labels, with the agreement term, refine how it tracks: the best student (the
# 4th of 8 DAgger iterations) walks the 10 s from all of docs/tracking.md's held-out starts, its mean
# joint angle error 0.081 rad against PPO's 0.141; later iterations return less. First run PPO:
#   choreograph run experiments/walk-ppo.yaml --run-dir runs/walk-ppo
name: walk-dagger-ppo
algorithm: dagger
task: {imitate: walk, reference_init: true, episode_seconds: 10}
policy: {type: mlp, hidden: [256, 256], init: ../runs/walk-ppo/trials/c0-s0}
seeds: [0]
budget: {iterations: 64}
params: {episodes: 8, every: 5, states: 64, horizon: 0.5, expert_iterations: 3, epochs: 30, velocity_cost: 0.003,
  student_cost: 3}
checkpoint: {every: 8}
dashboard: {motion_every: 40}
