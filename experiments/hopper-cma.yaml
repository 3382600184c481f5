# Linear-policy CMA-ES on Hopper (ARS-style: normalized observations, alive bonus removed from the
# fitness). Results are seed-sensitive, hence several seeds; ~10-20 minutes on 2 cores.
name: hopper-cma
algorithm: cma_es
task: Hopper-v5
policy: {type: linear}
seeds: [0, 1, 2]
budget: {episodes: 3000}
params: {sigma0: 0.3, popsize: 16, eval_episodes: 2, alive_bonus: 1.0}
