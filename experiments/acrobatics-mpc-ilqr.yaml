# mpc with the iLQR planner (experiments/walk-mpc-ilqr.yaml's) on cartwheel and backflip with
# DeepMimic's fall rule: only the pelvis, torso and head touching the ground is a fall (its
# humanoid3d character's EnableFallContact), so a cartwheel's hands may touch down. 10 s each.
name: acrobatics-mpc-ilqr
algorithm: mpc
task: {imitate: cartwheel, reference_init: false, fall_bodies: [pelvis, torso, head]}
policy: {type: open_loop, steps: 300}
seeds: [0]
budget: {iterations: 601}
params: {planner: ilqr, horizon: 0.5, position_cost: 1.0, velocity_cost: 0.003, action_cost: 0.01}
sweep:
  zip:
    task.imitate: [cartwheel, backflip]
dashboard: {motion_every: 100}
checkpoint: {every: 20}
