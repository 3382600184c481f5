# SAMCON on the spinkick clip (a harder one: a jump and a spin on one foot), its whole 1.28 s
# (38 control steps at 30 Hz) from the clip's start; the settings of walk-samcon.yaml.
name: spinkick-samcon
algorithm: samcon
task: {imitate: spinkick, reference_init: false}
policy: {type: open_loop, steps: 38}
seeds: [0]
budget: {iterations: 1000}  # samcon stops when the sequence is complete
params: {window: 3, samples: 1000, keep: 50, sigma: 0.1}
dashboard: {motion_every: 5}
