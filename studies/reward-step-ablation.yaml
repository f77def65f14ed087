description: >
  The reward-step ablation of the reference study (docs/reference-study/):
  honest (learned-reward) ML-IRL on Hopper-v5 with the reward net's learning rate and Adam steps
  per iteration varied, 2 seeds, 50k steps. The paper's setting is 1e-4 x 1.
algos: [ml-irl]
envs: [Hopper-v5]
seeds: 2
steps: 50000
out: results/reward-step-ablation
set:
  method.reward_lr: [0.0001, 0.001]
  method.reward_steps: [1, 10]
