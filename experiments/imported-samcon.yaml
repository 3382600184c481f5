# SAMCON (experiments/walk-samcon.yaml's) on two clips imported from BVH: GAMES-105's walk_forward
# (1 s) and run_forward (0.73 s), retargeted onto the humanoid by
#   choreograph clip import tests/data/games105/walk_forward.bvh -o experiments/clips/games105_walk_forward.txt
#   choreograph clip import tests/data/games105/run_forward.bvh -o experiments/clips/games105_run_forward.txt
# each over its length (30 and 22 control steps at 30 Hz).
name: imported-samcon
algorithm: samcon
task: {imitate: clips/games105_walk_forward.txt, reference_init: false}
policy: {type: open_loop, steps: 30}
seeds: [0]
budget: {iterations: 1000}  # samcon stops when the sequence is complete
params: {window: 3, samples: 1000, keep: 50, sigma: 0.1}
sweep:
  zip:
    task.imitate: [clips/games105_walk_forward.txt, clips/games105_run_forward.txt]
    policy.steps: [30, 22]
dashboard: {motion_every: 5}
