description: >
  The paper's ablation of the std clip sigma at L = 4 (every sigma in its
  released curves: 0.1 to 1000), 3 seeds.
algos: [ml-irl+soar, csil+soar]
envs: [Hopper-v5, Walker2d-v5, Ant-v5, Humanoid-v5]
critics: [4]
clip: [0.1, 0.5, 1, 5, 10, 50, 100, 500, 1000]
seeds: 3
out: results/sigma-ablation
