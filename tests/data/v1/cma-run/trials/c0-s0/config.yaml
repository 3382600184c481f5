name: old-cma
algorithm: cma_es
task: InvertedPendulum-v5
policy:
  type: linear
budget:
  episodes: null
  env_steps: null
  iterations: 4
params:
  popsize: 6
  sigma0: 0.5
seed: 0
