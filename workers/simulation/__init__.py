"""The simulation: what runs a job, in a worker process or in the coordinator (the in-process
executor, `replay`, `clip show`, and the coordinator's own environment for admission).

tasks.py builds a job's task (gymnasium's MuJoCo v5 environments, stepped by lean.py where it can,
or a tracking task from motion/); handlers.py answers each request kind with rollouts (rollout.py),
PPO's slot collection (collect.py) or samcon's windows (samcon.py). It imports the contract and
nothing else of ours.
"""
