description: >
  soar's reference study (docs/reference-study/, issue 13): Hopper-v5, ML-IRL and
  ML-IRL+SOAR, critics on the env reward (the paper's public code) and on the learned reward
  (soar's default), 3 seeds, 100k steps, the shipped expert. Report it with
  `soar report docs/reference-study/runs --reference paper --out docs/reference-study/report`.
algos: [ml-irl, ml-irl+soar]
envs: [Hopper-v5]
critic-reward: [env, learned]
seeds: 3
steps: 100000
out: docs/reference-study/runs
workers: 1
