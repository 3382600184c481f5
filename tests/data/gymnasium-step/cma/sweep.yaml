name: gymnasium-step-cma
algorithm: cma_es
task: Hopper-v5
policy: {type: linear}
seeds: [0]
budget: {iterations: 5}
params: {popsize: 8, sigma0: 0.5}
sweep:
  grid:
    task: [Hopper-v5, Walker2d-v5]
