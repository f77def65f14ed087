description: >
  The paper's main comparison (its Figure 1 and results.md): the SOAR-boosted
  methods against their bases and the baselines, 16 demonstrations, 5 seeds, to each env's plot
  cap (Hopper 1M, Walker2d 1.5M, Ant 1.2M, Humanoid 1M policy-phase steps: soar's default
  --steps). About 250 runs of 1-1.5M steps: meant for a cluster (add --backend slurm).
algos: [ml-irl, ml-irl+soar, ml-irl-sa, ml-irl-sa+soar, rkl, rkl+soar, csil, csil+soar, gail, sqil, opt-ail]
envs: [Hopper-v5, Walker2d-v5, Ant-v5, Humanoid-v5]
seeds: 5
out: results/main-grid
