name: old-cma
algorithm: cma_es
task: InvertedPendulum-v5
policy:
  type: linear
seeds:
- 0
budget:
  iterations: 4
params:
  popsize: 6
  sigma0: 0.5
checkpoint:
  every: 2
  keep: 2
dashboard:
  motion_every: 0
