# SAMCON on the walk clip: one cycle and a bit (40 control steps, 1.33 s at 30 Hz) of open-loop PD
# offsets from the clip's start, 0.1 s windows of 1000 samples, the 50 best states kept.
name: walk-samcon
algorithm: samcon
task: {imitate: walk, reference_init: false}
policy: {type: open_loop, steps: 40}
seeds: [0]
budget: {iterations: 1000}  # samcon stops when the sequence is complete
params: {window: 3, samples: 1000, keep: 50, sigma: 0.1}
dashboard: {motion_every: 5}
