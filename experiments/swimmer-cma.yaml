# Linear-policy CMA-ES on Swimmer, the seeds and budget of swimmer-ars.yaml, for docs/results.md.
name: swimmer-cma
algorithm: cma_es
task: Swimmer-v5
policy: {type: linear}
seeds: [0, 1, 2]
budget: {episodes: 1500}
params: {sigma0: 0.5, popsize: 16}
