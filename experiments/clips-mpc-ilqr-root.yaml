# mpc with the iLQR planner on the five clips of experiments/clips-mpc-ilqr.yaml, planning 1 s
# ahead (a jump's or a backflip's flight and landing within one plan) with the root's translation
# weighed 10 times a joint angle (root_position_cost: in flight nothing else steers where the
# character lands) and DeepMimic's fall rule (experiments/acrobatics-mpc-ilqr.yaml's). 10 s each.
name: clips-mpc-ilqr-root
algorithm: mpc
task: {imitate: run, reference_init: false, fall_bodies: [pelvis, torso, head]}
policy: {type: open_loop, steps: 300}
seeds: [0]
budget: {iterations: 601}
params:
  planner: ilqr
  horizon: 1.0
  position_cost: 1.0
  root_position_cost: 10.0
  velocity_cost: 0.003
  action_cost: 0.01
sweep:
  zip:
    task.imitate: [run, jump, spinkick, cartwheel, backflip]
dashboard: {motion_every: 100}
checkpoint: {every: 20}
