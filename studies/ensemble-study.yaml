description: >
  soar's ensemble study (docs/ensemble-study/, issue 27): does a cheaper ensemble keep SOAR's
  benefit? Hopper-v5, critics on the env reward (where optimism shows within 100k steps: the
  reference study's ml-irl against ml-irl+soar), 3 seeds, 100k steps, the shipped expert. The
  independent arm (L = 4, the paper's) and L = 1 are the reference study's runs, copied here
  (same run ids: `sac.ensemble` is id-neutral at independent); the dropout (DroQ) and shared-trunk
  ensembles at L = 4 are new. Run with `soar run --study studies/ensemble-study.yaml`; report with
  `soar report docs/ensemble-study/runs --out docs/ensemble-study/report`.
envs: [Hopper-v5]
critic-reward: [env]
seeds: 3
steps: 100000
out: docs/ensemble-study/runs
workers: 2
parts:
  reused:
    description: ML-IRL (L = 1) and ML-IRL+SOAR (L = 4, independent pairs) - the reference study's runs
    algos: [ml-irl, ml-irl+soar]
  cheaper:
    description: ML-IRL+SOAR at L = 4 with one dropout pair (L stochastic passes) or one shared trunk
    algos: [ml-irl+soar]
    ensemble: [dropout, shared]
