# PPO balancing InvertedPendulum (return 1000) within ~30k env steps; about a minute on 2 cores.
name: ppo-pendulum
algorithm: ppo
task: InvertedPendulum-v5
policy: {type: mlp, hidden: [64, 64]}
seeds: [0, 1]
budget: {env_steps: 30000}
