description: >
  The paper's ablation of the number of critic pairs L (results.md: ML-IRL,
  sigma 5, 3 seeds): L = 1 (the base method's ensemble of one pair), 3, 4, 5, 10.
algos: [ml-irl+soar]
envs: [Hopper-v5, Walker2d-v5, Ant-v5, Humanoid-v5]
critics: [1, 3, 4, 5, 10]
clip: [5]
seeds: 3
out: results/critics-ablation
