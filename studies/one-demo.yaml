description: >
  The paper's appendix with one expert trajectory (results.md), 3 seeds.
algos: [ml-irl, ml-irl+soar, rkl, rkl+soar, csil, csil+soar]
envs: [Hopper-v5, Walker2d-v5, Ant-v5, Humanoid-v5]
experts: [1]
seeds: 3
out: results/one-demo
